"""What the driving domain adds to the one :class:`~richpref.domains.Domain`: its extension.

:class:`DrivingExtension` holds the driving domain's environments (the training ones and the
test situations) and its own optimiser for rewards that are not hypotheses;
:func:`driving_parts` is how the driving domain's extension points (its study content, query
synthesis, rendering) reach it, refusing a domain of another kind on one line;
:func:`assemble` makes the :class:`~richpref.domains.Domain` of a driving build or of an
artifact's arrays, with its :class:`~richpref.driving.source.DrivingSource`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import jax.numpy as jnp
import numpy as np

from richpref.authors import AUTHORS_DELTA_SCALES
from richpref.domains.domain import Domain
from richpref.driving.dynamics import rollout_batch
from richpref.driving.optimizer import Solution, optimize_trajectories
from richpref.driving.scenarios import Environments
from richpref.driving.source import DrivingSource

if TYPE_CHECKING:
    from richpref.driving.pool import DomainConfig


@dataclass(frozen=True)
class DrivingExtension:
    """What the driving domain adds to the one :class:`~richpref.domains.Domain`.

    The domain's source (:class:`~richpref.driving.source.DrivingSource`) holds ``train``'s
    environments, then ``test``'s: its ``train_situations`` are ``0 .. E - 1``, its
    ``test_situations`` ``E .. E + S - 1``; ``train_actions`` and ``test_actions`` are the
    user car's controls, ``(E, K, T, 2)`` and ``(H, S, T, 2)``; ``config`` is a
    :class:`DomainConfig`.

    Attributes:
        train: the training environments (``E``).
        test: the test situations (``S``).
    """

    train: Environments
    test: Environments
    kind: ClassVar[str] = "driving"
    recipe: ClassVar[str] = "richpref.driving.artifact:RECIPE"
    """Where the artifact format finds the driving recipe (:mod:`richpref.driving.artifact`)."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The environments' arrays, ``train.starts``, ``test.kinds``, ..."""
        return {
            f"{split}.{f.name}": getattr(envs, f.name)
            for split, envs in (("train", self.train), ("test", self.test))
            for f in dataclasses.fields(Environments)
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> DrivingExtension:
        """Inverse of :meth:`arrays`."""
        names = [f.name for f in dataclasses.fields(Environments)]
        return cls(
            *(
                Environments(**{n: arrays[f"{split}.{n}"] for n in names})
                for split in ("train", "test")
            )
        )

    def optimal_test_features(self, domain: Domain, thetas: np.ndarray, seed: int) -> np.ndarray:
        """The optimal trajectories' features of rewards, by the driving optimiser.

        :meth:`Domain.optimal_test_features <richpref.domains.Domain.optimal_test_features>`
        for the driving domain.
        Each reward is optimised in every test situation; where a trajectory stored for a
        hypothesis scores higher under the reward, that one is kept (as :func:`best_known`
        does for the build), so regret against these is never negative.

        Args:
            domain: the driving domain.
            thetas: unit rewards, ``(N, 7)``, in the units of its hypotheses.
            seed: the optimiser's random restarts.

        Returns:
            ``(N, S, 7)``, as ``Phi / scale / norm``.
        """
        num, num_s = thetas.shape[0], len(self.test)
        index = np.tile(np.arange(num_s), num)
        solution = solve(
            np.repeat(thetas, num_s, axis=0) / domain.scale, self.test, index, domain.config, seed
        )
        found = (solution.features / domain.scale / domain.norm).reshape(num, num_s, 7)
        stored = np.einsum("nd,hsd->nhs", thetas, domain.test_features)  # (N, H, S)
        own = np.einsum("nd,nsd->ns", thetas, found)
        better = stored.max(axis=1) > own + 1e-12
        best = domain.test_features[stored.argmax(axis=1), np.arange(num_s)[None, :]]
        return np.where(better[..., None], best, found)


def driving_parts(domain: Domain) -> DrivingExtension:
    """A driving domain's :class:`DrivingExtension`.

    Raises:
        TypeError: for a domain of another kind, naming it.
    """
    if not isinstance(domain.extension, DrivingExtension):
        raise TypeError(
            f"this needs the driving domain (its environments and simulator); a "
            f"{domain.kind!r} domain ({domain.source.name}) has none: use a driving artifact."
        )
    return domain.extension


def query_states(domain: Domain, query: int) -> tuple[np.ndarray, np.ndarray]:
    """States of trajectories A and B of a driving query, each ``(T, 4)``."""
    parts = driving_parts(domain)
    starts = np.repeat(parts.train.starts[domain.query_env[query]][None], 2, axis=0)
    controls = np.stack(domain.query_actions(query))
    states = rollout_batch(
        jnp.asarray(starts, jnp.float32), jnp.asarray(controls, jnp.float32), domain.config.world
    )
    return np.asarray(states[0]), np.asarray(states[1])


def assemble(
    config: DomainConfig,
    extension: DrivingExtension,
    *,
    scale: np.ndarray,
    norm: float,
    **arrays: np.ndarray,
) -> Domain:
    """The :class:`~richpref.domains.Domain` of a driving build (or its artifact's arrays).

    Args:
        config: how it was built.
        extension: its environments.
        scale: per-feature scale, ``(7,)``.
        norm: the regret tables' divisor.
        **arrays: ``hypotheses``, ``truths``, ``plausible``, ``train_actions``,
            ``train_features``, ``query_env``, ``query_pair``, ``delta_phi``, ``delta_norm``,
            ``test_features``, ``test_actions``.
    """
    num_e, num_s = len(extension.train), len(extension.test)
    authors = np.array(AUTHORS_DELTA_SCALES) if config.units == "authors" else None
    return Domain(
        config=config,
        source=DrivingSource(config.world, extension.train.concatenate(extension.test)),
        scale=scale,
        train_situations=np.arange(num_e, dtype=np.int64),
        test_situations=np.arange(num_e, num_e + num_s, dtype=np.int64),
        difference_scale=authors,
        norm=float(norm),
        normalization=config.delta_normalization,
        extension=extension,
        **arrays,
    )


def solve(thetas, envs: Environments, index, config: DomainConfig, seed: int) -> Solution:
    """Optimal trajectories of rewards in environments, by a domain config's optimiser.

    Args:
        thetas: rewards on raw features, ``(N, 7)``.
        envs: the environments.
        index: each reward's environment, ``(N,)``.
        config: the domain config (its world and optimiser settings).
        seed: the random restarts'.
    """
    return optimize_trajectories(
        thetas,
        envs.starts[index],
        envs.other_states[index],
        config.world,
        num_restarts=config.optimizer.num_restarts,
        num_samples=config.optimizer.num_samples,
        iterations=config.optimizer.iterations,
        linesearch_steps=config.optimizer.linesearch_steps,
        polish_restarts=config.optimizer.polish_restarts,
        polish_steps=config.optimizer.polish_steps,
        tolerance=config.optimizer.tolerance,
        seed=seed,
    )
