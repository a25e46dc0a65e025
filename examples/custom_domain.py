"""Your own domain in forty lines: a pure-NumPy simulator, features, then rich queries.

Any object with the attributes and methods of ``richpref.domains.TrajectorySource`` is a
domain: here a point pushed along a line for 5 steps, whose trajectories are described by
where it ends, how hard it was pushed, and how often the push changed direction. Run:
``python examples/custom_domain.py`` (seconds).
"""

import numpy as np
from _tiny import TINY, tiny

from richpref.domains import FeatureDomainConfig, Trajectory, build_feature_domain
from richpref.experiments.demo import run_demo, summary


# --8<-- [start:source]
class PointMass:
    """A point on a line, pushed by an action in [-1, 1] at each of 5 steps."""

    name = "point-mass"
    feature_names = ("position", "effort", "wiggle")
    horizon = 5
    action_low, action_high = np.array([-1.0]), np.array([1.0])

    def __init__(self):
        self.feature_descriptions = {
            "position": "ending far to the right",
            "effort": "pushing hard",
            "wiggle": "changing direction",
        }

    def situations(self, num, seed):
        """``num`` start positions (in hundredths), drawn from ``seed``."""
        return np.random.default_rng(seed).integers(0, 100, num)

    def rollout(self, situation, actions):
        """The positions visited by pushing with ``actions`` ``(5, 1)``."""
        positions = situation / 100 + np.concatenate([[0.0], np.cumsum(actions[:, 0])])
        return Trajectory(positions[:, None], actions, np.zeros(self.horizon))

    def features(self, trajectory):
        """Where it ends, how hard it was pushed, how often the push changed direction."""
        push, x = trajectory.actions[:, 0], trajectory.observations[:, 0]
        return np.array([x[-1], np.mean(push**2), np.mean(np.abs(np.diff(push)))])

    def frames(self, situation, actions):
        """Nothing to draw."""
        return None

    def distance(self, a, b):
        """The largest gap between the two points at one time step."""
        return float(np.abs(a.observations - b.observations).max())


# --8<-- [end:source]


# --8<-- [start:domain]
domain = build_feature_domain(PointMass(), TINY if tiny() else FeatureDomainConfig())
print(f"{domain.delta_phi.shape[0]} queries, {len(domain.hypotheses)} hypotheses")
# --8<-- [end:domain]
# --8<-- [start:queries]
print(summary(run_demo(num_queries=10, num_runs=20, domain=domain)))
# --8<-- [end:queries]
