"""A random toy domain: the smallest thing that plugs into the learning core.

Each environment offers a handful of candidate "trajectories", given directly by their feature
counts. Queries compare two candidates of a training environment; regret is measured by
letting each hypothesis pick its best candidate in each test environment. Any domain with
features (driving, a robot arm, a recommender) hands the core the same arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from richpref.learning.metrics import best_stored_features
from richpref.learning.particles import sample_sphere


@dataclass(frozen=True)
class ToyDomain:
    """Arrays a domain hands the learning core.

    Attributes:
        hypotheses: unit-norm weights, shape ``(num_hypotheses, num_features)``.
        delta_phi: the query pool, shape ``(num_queries, num_features)``, norms at most one.
        test_features: feature counts of every hypothesis' best candidate in every test
            environment, shape ``(num_hypotheses, num_test_envs, num_features)``.
        truths: indices of the ground truths in ``hypotheses``, shape ``(num_truths,)``.
    """

    hypotheses: np.ndarray
    delta_phi: np.ndarray
    test_features: np.ndarray
    truths: np.ndarray
    kind: ClassVar[str] = "toy"
    """The kind of domain (a built :class:`~richpref.domains.Domain`'s is its extension's)."""

    @property
    def num_features(self) -> int:
        """Number of features."""
        return self.hypotheses.shape[1]

    def optimal_test_features(self, thetas: np.ndarray, seed: int = 0) -> np.ndarray:
        """Each reward's best of the candidates its hypotheses chose, ``(R, S, d)``.

        The toy domain's trajectories are a fixed set of candidates (``seed`` is unused).
        """
        return best_stored_features(np.atleast_2d(thetas), self.test_features)


def make_toy_domain(
    *,
    num_features: int = 4,
    num_hypotheses: int = 300,
    num_train_envs: int = 20,
    num_test_envs: int = 10,
    candidates_per_env: int = 12,
    num_truths: int = 10,
    seed: int = 0,
) -> ToyDomain:
    """Builds a random toy domain, deterministically from ``seed``.

    Args:
        num_features: feature dimension.
        num_hypotheses: hypotheses drawn uniformly on the sphere.
        num_train_envs: environments whose candidate pairs form the pool.
        num_test_envs: environments for regret.
        candidates_per_env: candidate trajectories per environment.
        num_truths: ground truths drawn from the hypotheses (without replacement).
        seed: the seed of every random choice.

    Returns:
        The domain; its pool has ``num_train_envs * C * (C - 1) / 2`` queries.
    """
    rng = np.random.default_rng(seed)
    hypotheses = sample_sphere(num_hypotheses, num_features, rng=rng)
    train = rng.normal(size=(num_train_envs, candidates_per_env, num_features))
    first, second = np.triu_indices(candidates_per_env, k=1)
    delta_phi = (train[:, first] - train[:, second]).reshape(-1, num_features)
    delta_phi /= np.linalg.norm(delta_phi, axis=1).max()
    test = rng.normal(size=(num_test_envs, candidates_per_env, num_features))
    best = np.argmax(np.einsum("hd,ecd->hec", hypotheses, test), axis=2)  # (H, E)
    test_features = test[np.arange(num_test_envs)[None, :], best]
    truths = rng.choice(num_hypotheses, size=min(num_truths, num_hypotheses), replace=False)
    return ToyDomain(hypotheses, delta_phi, test_features, np.sort(truths))
