"""Rich queries on the MuJoCo arm Reacher-v5: pool, simulated users, measures.

Needs the extra: ``pip install 'richpref[mujoco]'``. Run: ``python examples/reacher.py`` (about
two minutes; ``--tiny``: seconds).
"""

from _tiny import TINY, tiny

from richpref.domains import GymnasiumSource, build_feature_domain
from richpref.domains.mujoco import REACHER, REACHER_CONFIG, REACHER_HORIZON
from richpref.experiments.demo import run_demo, summary

# Five features (distance to the target, effort, speed, elbow bend, jerk) over 30 steps.
source = GymnasiumSource("Reacher-v5", REACHER, horizon=8 if tiny() else REACHER_HORIZON)
domain = build_feature_domain(source, TINY if tiny() else REACHER_CONFIG)
print(f"{domain.delta_phi.shape[0]} queries, {len(domain.hypotheses)} hypotheses")
results = run_demo(
    num_queries=20 if not tiny() else 6, num_runs=20 if not tiny() else 4, domain=domain
)
print(summary(results))
