"""What a person can see: the drives of a domain as paths, and which queries look different.

The learner sees a query as its feature difference, normalised per query to unit norm by
default; a person sees two physical drives. Two drives can differ strongly in scaled
feature units (say, in the heading feature) while the two cars never get more than a few
centimetres of road apart, and a person watching them side by side then has to guess. The
study therefore shows only queries whose drives pass a criterion in world units:

* **separation**: the largest distance between the two user cars at the same time step,
  ``max_t |p_A(t) - p_B(t)|``, must be at least ``min_separation``;
* **travel**: each drive's displacement ``|p(T) - p(0)|``, how far the car ends from where
  it started, must be at least ``min_travel``.

Both defaults are one car length (:data:`CAR_LENGTH`, 0.09), for the same reason. Cars
closer than that overlap at every moment when drawn at the same place, and a person
comparing two panels sees one drive twice. A car that ends within its own length of where
it started overlaps the outline of its start in the still image, and reads as one that
never moved. (Displacement, not path length: a car that wiggles in place has a long path
and shows nothing.) A car that brakes and stops after more than its length is still shown.
``docs/study.md`` (Perceptibility) gives the measurements behind both defaults.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from richpref.domains.domain import Domain
from richpref.driving.dynamics import rollout_batch
from richpref.driving.extension import driving_parts
from richpref.driving.world import CAR_LENGTH, World


def _with_start(starts: np.ndarray, controls: np.ndarray, world: World) -> np.ndarray:
    """States from ``starts`` ``(N, 4)`` under ``controls`` ``(N, T, 2)``, start included.

    Returns:
        ``(N, T + 1, 4)``.
    """
    states = np.asarray(
        rollout_batch(jnp.asarray(starts, jnp.float32), jnp.asarray(controls, jnp.float32), world)
    )
    return np.concatenate([np.asarray(starts, np.float32)[:, None, :], states], axis=1)


@dataclass(frozen=True)
class DomainPaths:
    """Every trajectory of a domain that a person can be shown, as states with the start first.

    Attributes:
        train: ``(E, K, T + 1, 4)``: each plausible reward's optimum in each training env.
        train_other: ``(E, T + 1, 4)``: the other car in each training environment.
        test: ``(H, S, T + 1, 4)``: each hypothesis's optimum in each test situation.
        test_other: ``(S, T + 1, 4)``: the other car in each test situation.
    """

    train: np.ndarray
    train_other: np.ndarray
    test: np.ndarray
    test_other: np.ndarray

    @classmethod
    def of(cls, domain: Domain) -> DomainPaths:
        """Rolls out every stored control sequence of the driving ``domain``."""
        world, parts = domain.config.world, driving_parts(domain)
        num_env, num_k, horizon, _ = domain.train_actions.shape
        starts = np.repeat(parts.train.starts, num_k, axis=0)
        train = _with_start(starts, domain.train_actions.reshape(-1, horizon, 2), world)
        num_h, num_s = domain.test_actions.shape[:2]
        starts = np.tile(parts.test.starts, (num_h, 1))
        test = _with_start(starts, domain.test_actions.reshape(-1, horizon, 2), world)

        def other(envs):
            return np.concatenate([envs.other_start[:, None], envs.other_states], axis=1)

        return cls(
            train.reshape(num_env, num_k, horizon + 1, 4),
            other(parts.train),
            test.reshape(num_h, num_s, horizon + 1, 4),
            other(parts.test),
        )

    def query(self, domain: Domain, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The states of trajectories A and B of ``queries`` ``(Q,)``, each ``(Q, T + 1, 4)``."""
        queries = np.asarray(queries)
        env, pair = domain.query_env[queries], domain.query_pair[queries]
        return self.train[env, pair[:, 0]], self.train[env, pair[:, 1]]


@dataclass(frozen=True)
class Visibility:
    """How different the two drives of each query look, in world units.

    Attributes:
        separation: ``(Q,)``: the largest distance between the two user cars at one time.
        travel_a: ``(Q,)``: how far drive A's car ends from its start, ``|p(T) - p(0)|``;
            ``travel_b`` likewise for B.
    """

    separation: np.ndarray
    travel_a: np.ndarray
    travel_b: np.ndarray


def visibility(a: np.ndarray, b: np.ndarray) -> Visibility:
    """Separation and travel of pairs of drives.

    Args:
        a: the states of drive A, ``(Q, T + 1, 4)`` (x and y first), start included.
        b: the same for drive B, from the same start.

    Returns:
        The measures, each ``(Q,)``.
    """
    pa, pb = np.asarray(a, np.float64)[..., :2], np.asarray(b, np.float64)[..., :2]

    def travel(p):  # displacement, start to end
        return np.linalg.norm(p[:, -1] - p[:, 0], axis=-1)

    separation = np.linalg.norm(pa - pb, axis=-1).max(axis=1)
    return Visibility(separation, travel(pa), travel(pb))


@dataclass(frozen=True)
class PerceptibilityCriterion:
    """When a person can tell a query's two drives apart (see the module docstring).

    Attributes:
        min_separation: the two user cars must at some time be at least this far apart
            (world units; default one car length).
        min_travel: each user car must end at least this far from its start (default one
            car length).
    """

    min_separation: float = CAR_LENGTH
    min_travel: float = CAR_LENGTH

    def __post_init__(self) -> None:
        for name in ("min_separation", "min_travel"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"{name} must be a number, got {value!r}.")
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")

    def passes(self, measured: Visibility) -> np.ndarray:
        """Boolean ``(Q,)``: which queries pass."""
        return (
            (measured.separation >= self.min_separation)
            & (measured.travel_a >= self.min_travel)
            & (measured.travel_b >= self.min_travel)
        )


def perceptible_queries(
    domain: Domain,
    criterion: PerceptibilityCriterion | None = None,
    paths: DomainPaths | None = None,
) -> np.ndarray:
    """The indices of the pool queries whose drives pass ``criterion``, ascending.

    Args:
        domain: the built domain.
        criterion: the criterion (default: :class:`PerceptibilityCriterion` ``()``).
        paths: the domain's rollouts, when already computed.

    Returns:
        ``(Q,)`` int64 indices into ``domain.delta_phi``.
    """
    criterion = criterion or PerceptibilityCriterion()
    paths = paths or DomainPaths.of(domain)
    everything = np.arange(domain.delta_phi.shape[0])
    return everything[criterion.passes(visibility(*paths.query(domain, everything)))]
