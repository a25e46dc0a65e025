"""Feature sets for two of Gymnasium's classic-control environments, in plain words.

Each feature is a mean over the trajectory's steps (or a difference between its end and its
start), so its size does not grow with the horizon; richpref scales every feature by its
spread over random actions anyway.

``Pendulum-v1`` (observation ``(cos a, sin a, angular velocity)`` with ``a = 0`` upright;
action: the motor's torque in [-2, 2]), :data:`PENDULUM`:

1. ``upright``: mean ``cos a``: the pendulum points up (1) rather than down (-1).
2. ``spin``: mean ``|angular velocity| / 8``: how fast it swings (8 is the environment's
   limit).
3. ``effort``: mean ``|torque| / 2``: how hard the motor pushes.
4. ``jerk``: mean ``|torque_t - torque_{t-1}| / 4``: how abruptly the torque changes.
5. ``lean``: mean ``sin a``: which side of vertical it leans to (positive: counter-clockwise).

``MountainCarContinuous-v0`` (observation ``(position, velocity)``, position in [-1.2, 0.6],
the flag at 0.45; action: the engine's force in [-1, 1]), :data:`MOUNTAIN_CAR`:

1. ``progress``: final position minus start position: how far towards the flag it gets.
2. ``height``: mean ``sin(3 position)``: how high up the hills the car is (the track's height).
3. ``speed``: mean ``|velocity| / 0.07``: how fast the car moves (0.07 is the limit).
4. ``effort``: mean ``force^2``: how much engine force it uses.
5. ``backwards``: the share of steps moving left (velocity < 0), away from the flag: backing
   up the left hill to gather momentum. (The share of steps at the flag would be a natural
   feature, but random actions never get there, so it has no spread to scale by.)
"""

from __future__ import annotations

import numpy as np

from richpref.domains.gymnasium_source import FeatureSet
from richpref.domains.protocol import Trajectory


def pendulum_features(trajectory: Trajectory) -> np.ndarray:
    """:data:`PENDULUM`'s features of a ``Pendulum-v1`` trajectory, ``(5,)``."""
    cos_a, sin_a, velocity = trajectory.observations[1:].T
    torque = trajectory.actions[:, 0]
    changes = np.abs(np.diff(torque, prepend=0.0))
    return np.array(
        [
            cos_a.mean(),
            np.abs(velocity).mean() / 8.0,
            np.abs(torque).mean() / 2.0,
            changes.mean() / 4.0,
            sin_a.mean(),
        ]
    )


PENDULUM = FeatureSet(
    names=("upright", "spin", "effort", "jerk", "lean"),
    descriptions={
        "upright": "keeping the pendulum pointing up",
        "spin": "swinging fast",
        "effort": "the motor pushing hard",
        "jerk": "the push changing abruptly",
        "lean": "leaning to the left (counter-clockwise) of vertical",
    },
    function=pendulum_features,
    spec="richpref.domains.classic_control:PENDULUM",
)
"""The features of ``Pendulum-v1`` (module docstring)."""


def mountain_car_features(trajectory: Trajectory) -> np.ndarray:
    """:data:`MOUNTAIN_CAR`'s features of a ``MountainCarContinuous-v0`` trajectory, ``(5,)``."""
    positions, velocity = trajectory.observations.T
    force = trajectory.actions[:, 0]
    after = positions[1:]
    return np.array(
        [
            positions[-1] - positions[0],
            np.sin(3.0 * after).mean(),
            np.abs(velocity[1:]).mean() / 0.07,
            np.mean(force**2),
            np.mean(velocity[1:] < 0),
        ]
    )


MOUNTAIN_CAR = FeatureSet(
    names=("progress", "height", "speed", "effort", "backwards"),
    descriptions={
        "progress": "getting closer to the flag on the right",
        "height": "being high up on the hills",
        "speed": "driving fast",
        "effort": "using a lot of engine force",
        "backwards": "rolling backwards, away from the flag",
    },
    function=mountain_car_features,
    spec="richpref.domains.classic_control:MOUNTAIN_CAR",
)
"""The features of ``MountainCarContinuous-v0`` (module docstring)."""
