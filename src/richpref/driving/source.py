"""The driving domain through the domain protocol (:mod:`richpref.domains.protocol`).

:class:`DrivingSource` is the driving world as a
:class:`~richpref.domains.protocol.TrajectorySource`: a situation is one of its environments
(a built domain's source holds the training environments, then the test situations: ids
``0 .. E - 1`` and ``E .. E + S - 1``), an action sequence is the user car's controls
``(T, 2)`` within the world's bounds, the recorded observations are the user car's state and
the other car's side by side, ``(T + 1, 8)`` (the start first), Phi is the paper's seven
features (:func:`~richpref.driving.features.trajectory_features`, the same function the pool
was built with, so the numbers are the pool's), and the distance between two drives is the
study's separation: the largest distance between the two user cars at one time step
(:mod:`richpref.driving.perceptibility`). The driving study draws states on its own canvas, so
``frames`` returns None.

The driving domain has its own builder (:func:`~richpref.driving.pool.build_domain`: the
plausibility filter, the L-BFGS and Newton optimiser); it returns the one
:class:`~richpref.domains.Domain` with this source, so generic code sees driving as any domain.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from richpref.domains.protocol import Trajectory
from richpref.driving.dynamics import rollout_batch
from richpref.driving.features import trajectory_features
from richpref.driving.scenarios import Environments
from richpref.driving.world import FEATURE_DESCRIPTIONS, FEATURE_NAMES, World


class DrivingSource:
    """Driving environments as a domain source (module docstring).

    Args:
        world: the simulator's constants.
        environments: the situations, in the order of their ids.
    """

    name = "driving"
    feature_names = FEATURE_NAMES

    def __init__(self, world: World, environments: Environments) -> None:
        self.feature_descriptions = dict(FEATURE_DESCRIPTIONS)
        self.world = world
        self.environments = environments
        self.horizon = self.world.horizon
        self.action_high = np.array([self.world.steer_bound, self.world.accel_bound])
        self.action_low = -self.action_high

    def situations(self, num: int, seed: int) -> np.ndarray:
        """``num`` distinct environment indices drawn from ``seed``, ``(num,)`` int64.

        Raises:
            ValueError: when the source has fewer environments.
        """
        if num > len(self.environments):
            raise ValueError(f"the source has {len(self.environments)} environments, not {num}.")
        rng = np.random.default_rng(seed)
        return np.sort(rng.choice(len(self.environments), num, replace=False)).astype(np.int64)

    def rollout(self, situation: int, actions: np.ndarray) -> Trajectory:
        """The drive of ``actions`` ``(T, 2)`` in environment ``situation``.

        Returns:
            Observations ``(T + 1, 8)``: the user car's ``(x, y, heading, speed)`` and the
            other car's, the start first.
        """
        envs = self.environments
        actions = np.clip(np.asarray(actions, np.float64), self.action_low, self.action_high)
        start = envs.starts[situation]
        states = np.asarray(
            rollout_batch(
                jnp.asarray(start[None], jnp.float32),
                jnp.asarray(actions[None], jnp.float32),
                self.world,
            )
        )[0]
        user = np.vstack([start, states])
        other = np.vstack([envs.other_start[situation], envs.other_states[situation]])
        return Trajectory(np.hstack([user, other]), actions, np.zeros(self.horizon))

    def features(self, trajectory: Trajectory) -> np.ndarray:
        """The seven features, as the pool computes them, ``(7,)`` float64."""
        obs = trajectory.observations
        phi = trajectory_features(
            jnp.asarray(obs[0, :4], jnp.float32),
            jnp.asarray(trajectory.actions, jnp.float32),
            jnp.asarray(obs[1:, 4:], jnp.float32),
            self.world,
        )
        return np.asarray(phi, np.float64)

    def frames(self, situation: int, actions: np.ndarray) -> None:
        """None: the driving study draws states on its own canvas."""
        return None

    def distance(self, a: Trajectory, b: Trajectory) -> float:
        """The largest distance between the two user cars at one time step (world units)."""
        pa, pb = a.observations[:, :2], b.observations[:, :2]
        return float(np.linalg.norm(pa - pb, axis=1).max())
