"""Simulated users: answer queries from a ground truth theta with their own noise.

A simulated user has its own observation model (the paper's beta_s, epsilon_s), separate from
the learner's model of it (beta_m, epsilon_m), and its own random stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from richpref.learning import ObservationModel, sample_answer


@dataclass
class SimulatedUser:
    """A user with weights ``theta`` answering by ``model``.

    Attributes:
        model: the user's own noise (``math.inf`` betas for an oracle).
        theta: the ground truth, shape ``(num_features,)``.
        rng: this user's random stream.
    """

    model: ObservationModel
    theta: np.ndarray
    rng: np.random.Generator

    def answer(self, delta_phi: np.ndarray) -> tuple[int, int]:
        """Answers a query given its difference ``delta_phi`` ``(num_features,)``."""
        return sample_answer(self.model, self.theta, delta_phi, self.rng)


def make_users(
    model: ObservationModel, thetas: np.ndarray, seed: int | np.random.SeedSequence
) -> list[SimulatedUser]:
    """One user per row of ``thetas`` ``(num_runs, num_features)``, with independent streams."""
    if not isinstance(seed, np.random.SeedSequence):
        seed = np.random.SeedSequence(seed)
    streams = seed.spawn(len(thetas))
    return [
        SimulatedUser(model, np.asarray(theta), np.random.default_rng(stream))
        for theta, stream in zip(thetas, streams, strict=True)
    ]


def answer_batch(
    users: Sequence[SimulatedUser], delta_phi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each user answers its own query.

    Args:
        users: ``num_runs`` users.
        delta_phi: their queries' differences, shape ``(num_runs, num_features)``.

    Returns:
        ``(choices, features)``, each of shape ``(num_runs,)``.
    """
    answers = [user.answer(row) for user, row in zip(users, delta_phi, strict=True)]
    return np.array([a[0] for a in answers]), np.array([a[1] for a in answers])
