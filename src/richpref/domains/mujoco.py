"""A feature set for Gymnasium's MuJoCo arm ``Reacher-v5``, in plain words.

``Reacher-v5`` is a two-joint arm on a table whose fingertip should reach a target placed at
random by each reset (a situation is a reset seed, so a target). Its observation is
``(cos q1, cos q2, sin q1, sin q2, target x, target y, q1 velocity, q2 velocity, fingertip -
target x, fingertip - target y)``; an action is the two joints' torques in [-1, 1].
:data:`REACHER`'s features, each a mean over the steps:

1. ``distance``: the fingertip's distance to the target (world units; the arm is 0.21 long).
2. ``effort``: ``|torques|^2``: how hard the motors push.
3. ``speed``: ``|joint velocities|``: how fast the arm moves.
4. ``bend``: ``1 - cos q2``: how much the elbow is bent (0 straight, 2 folded back).
5. ``jerk``: ``|torques_t - torques_{t-1}|``: how abruptly the push changes.

MuJoCo is an optional extra: ``pip install 'richpref[mujoco]'``. :data:`REACHER_HORIZON`
(30 steps, 0.6 s) and :data:`REACHER_CONFIG` (100 hypotheses, 5 test situations) keep the
default build within a few minutes on two cores (``benchmarks/bench_domains.py``).
"""

from __future__ import annotations

import numpy as np

from richpref.domains.build import FeatureDomainConfig
from richpref.domains.gymnasium_source import FeatureSet
from richpref.domains.protocol import Trajectory

REACHER_HORIZON = 30
"""Actions per ``Reacher-v5`` trajectory (its episodes are 50)."""
REACHER_CONFIG = FeatureDomainConfig(num_hypotheses=100, num_test_situations=5)
"""The default size of a ``Reacher-v5`` domain (a MuJoCo step costs ~5x a pendulum's)."""


def reacher_features(trajectory: Trajectory) -> np.ndarray:
    """:data:`REACHER`'s features of a ``Reacher-v5`` trajectory, ``(5,)``."""
    after = trajectory.observations[1:]
    torques = trajectory.actions
    changes = np.linalg.norm(np.diff(torques, axis=0, prepend=np.zeros((1, 2))), axis=1)
    return np.array(
        [
            np.linalg.norm(after[:, 8:10], axis=1).mean(),
            np.sum(torques**2, axis=1).mean(),
            np.linalg.norm(after[:, 6:8], axis=1).mean(),
            (1.0 - after[:, 1]).mean(),
            changes.mean(),
        ]
    )


REACHER = FeatureSet(
    names=("distance", "effort", "speed", "bend", "jerk"),
    descriptions={
        "distance": "the fingertip staying far from the target",
        "effort": "the motors pushing hard",
        "speed": "the arm moving fast",
        "bend": "the elbow bent",
        "jerk": "the push changing abruptly",
    },
    function=reacher_features,
    spec="richpref.domains.mujoco:REACHER",
)
"""The features of ``Reacher-v5`` (module docstring)."""
