"""The one built domain: :class:`Domain`, what the learning core, the experiments and the study use.

Every builder returns a :class:`Domain`: the generic one
(:func:`~richpref.domains.build.build_feature_domain`, any
:class:`~richpref.domains.protocol.TrajectorySource`) and the driving one
(:func:`~richpref.driving.pool.build_domain`, whose source is
:class:`~richpref.driving.source.DrivingSource`). What only one kind of domain has lives in a
typed **extension** (:class:`DomainExtension`), not in a second class: the driving domain's
(:class:`~richpref.driving.pool.DrivingExtension`) holds its environments and its own
trajectory optimiser. Code above ``domains/`` reads the common fields, and asks
:attr:`Domain.kind` only where a domain's own extension point (the driving study's canvas,
query synthesis) is needed.

Situations are the source's ids: ``source.rollout(train_situations[e], train_actions[e, k])``
is plausible reward ``k``'s trajectory in training situation ``e``, and
``source.rollout(test_situations[s], test_actions[h, s])`` hypothesis ``h``'s optimum in test
situation ``s``, for every domain.

Shapes: ``P`` queries, ``H`` hypotheses, ``K`` plausible rewards, ``E`` training situations,
``S`` test situations, ``T`` horizon, ``A`` action dimension, ``d`` features.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from richpref.domains.protocol import Trajectory, TrajectorySource
from richpref.learning.metrics import best_stored_features

Normalization = Literal["unit", "clip", "max"]
"""How a query's scaled difference is brought to norm at most one: divided by its norm
(``"unit"``), by ``max(1, norm)`` (``"clip"``) or by the pool's largest norm (``"max"``)."""


@runtime_checkable
class DomainExtension(Protocol):
    """What one kind of domain adds to :class:`Domain` (its own extension point).

    Attributes:
        kind: the domain's kind, e.g. ``"driving"`` (:attr:`Domain.kind`).
    """

    kind: str

    def arrays(self) -> dict[str, np.ndarray]:
        """The extension's arrays, by name, as an artifact stores them."""


@dataclass(frozen=True)
class Domain:
    """A built domain (module docstring).

    Attributes:
        config: how it was built (the builder's config: a
            :class:`~richpref.domains.build.FeatureDomainConfig`, or the driving domain's).
        source: the trajectories' simulator and features.
        scale: per-feature scale, ``(d,)``; rewards are ``theta . Phi / scale``.
        hypotheses: ``(H, d)``, unit norm.
        truths: ground-truth indices into ``hypotheses``, ``(num_truths,)``.
        plausible: the plausible rewards, ``(K, d)``.
        train_situations: the source's ids of the training situations, ``(E,)``;
            ``test_situations``: of the test situations, ``(S,)``.
        train_actions: each plausible reward's optimal actions in each training situation,
            ``(E, K, T, A)``; ``train_features``: their raw Phi, ``(E, K, d)``.
        query_env: each query's training situation (an index into ``train_situations``),
            ``(P,)``; ``query_pair``: its two plausible-reward indices (A, B), ``(P, 2)``.
        delta_phi: ``(P, d)``, scaled, with norms at most one.
        delta_norm: each query's norm of ``(Phi_A - Phi_B) / delta_scale`` before
            normalisation, ``(P,)``.
        test_features: every hypothesis' optimal trajectory's ``Phi / scale / norm`` in every
            test situation, ``(H, S, d)``; ``test_actions``: its actions, ``(H, S, T, A)``.
        difference_scale: what each raw feature difference is divided by before
            normalisation, ``(d,)``, where it is not :attr:`scale` (the driving domain's
            ``units="authors"``); None otherwise (see :attr:`delta_scale`).
        norm: what the regret tables (and, for ``"max"``, ``delta_phi``) are divided by.
        normalization: how ``delta_phi`` was normalised (:data:`Normalization`).
        extension: what this kind of domain adds (:class:`DomainExtension`), or None.
    """

    config: Any
    source: TrajectorySource
    scale: np.ndarray
    hypotheses: np.ndarray
    truths: np.ndarray
    plausible: np.ndarray
    train_situations: np.ndarray
    test_situations: np.ndarray
    train_actions: np.ndarray
    train_features: np.ndarray
    query_env: np.ndarray
    query_pair: np.ndarray
    delta_phi: np.ndarray
    delta_norm: np.ndarray
    test_features: np.ndarray
    test_actions: np.ndarray
    difference_scale: np.ndarray | None = None
    norm: float = 1.0
    normalization: Normalization = "unit"
    extension: DomainExtension | None = None

    @property
    def kind(self) -> str:
        """The extension's kind (``"driving"``), or ``"generic"`` for a domain without one."""
        return "generic" if self.extension is None else self.extension.kind

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The source's feature names, ``(d,)``."""
        return tuple(self.source.feature_names)

    @property
    def delta_scale(self) -> np.ndarray:
        """What each raw feature difference is divided by before normalisation, ``(d,)``.

        :attr:`difference_scale`, or :attr:`scale` where that is None.
        """
        return self.scale if self.difference_scale is None else self.difference_scale

    def query_actions(self, query: int) -> tuple[np.ndarray, np.ndarray]:
        """The action sequences of trajectories A and B of a query, each ``(T, A)``."""
        env, (a, b) = self.query_env[query], self.query_pair[query]
        return self.train_actions[env, a], self.train_actions[env, b]

    def query_trajectories(self, query: int) -> tuple[Trajectory, Trajectory]:
        """The recorded trajectories A and B of a query."""
        situation = int(self.train_situations[self.query_env[query]])
        return tuple(self.source.rollout(situation, a) for a in self.query_actions(query))

    def query_delta(self, features_a: np.ndarray, features_b: np.ndarray) -> np.ndarray:
        """The learner's ``delta_phi`` of trajectory pairs that need not be in the pool.

        The pool's own recipe: ``(Phi_A - Phi_B) / delta_scale``, then divided by its norm
        (``"unit"``), by ``max(1, norm)`` (``"clip"``) or by the pool's largest norm
        :attr:`norm` (``"max"``).

        Args:
            features_a: raw Phi of trajectories A, ``(N, d)``.
            features_b: raw Phi of trajectories B, ``(N, d)``.

        Returns:
            ``(N, d)``; rows of zero difference stay zero.
        """
        raw = np.asarray(features_a, np.float64) - np.asarray(features_b, np.float64)
        raw = raw / self.delta_scale
        norms = np.linalg.norm(raw, axis=1)
        divisor = {
            "unit": norms,
            "clip": np.maximum(1.0, norms),
            "max": np.full_like(norms, self.norm),
        }[self.normalization]
        return raw / np.where(divisor > 0, divisor, 1.0)[:, None]

    def optimal_test_features(self, thetas: np.ndarray, seed: int = 0) -> np.ndarray:
        """Features of the optimal trajectory of rewards that need not be hypotheses.

        What :attr:`test_features` holds for the hypotheses, for any unit rewards (ground
        truths off the grid, particles). A domain whose extension has an optimiser
        (``optimal_test_features(domain, thetas, seed)``: the driving domain's) optimises
        each in every test situation; any other takes, in each situation, the best under the
        reward of the trajectories its hypotheses' optima are. Either way regret against
        these is never negative.

        Args:
            thetas: unit rewards, ``(N, d)``, in the units of :attr:`hypotheses`.
            seed: the optimiser's random restarts (an extension's optimiser).

        Returns:
            ``(N, S, d)``, as ``Phi / scale / norm``.
        """
        thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
        optimise = getattr(self.extension, "optimal_test_features", None)
        if optimise is not None:
            return optimise(self, thetas, seed)
        return best_stored_features(thetas, self.test_features)

    def summary(self) -> dict[str, int]:
        """Its sizes, as a manifest and ``richpref pool info`` report them."""
        return {
            "num_queries": int(self.delta_phi.shape[0]),
            "num_hypotheses": int(self.hypotheses.shape[0]),
            "num_test_situations": int(self.test_features.shape[1]),
            "num_plausible": int(self.plausible.shape[0]),
            "num_train_situations": int(self.train_situations.size),
        }
