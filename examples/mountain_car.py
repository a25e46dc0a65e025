"""Rich queries on Gymnasium's MountainCarContinuous-v0: pool, simulated users, measures.

Needs the extra: ``pip install 'richpref[gymnasium]'``. Run: ``python examples/mountain_car.py``
(about two minutes; ``--tiny``: seconds).
"""

from _tiny import TINY, tiny

from richpref.domains import FeatureDomainConfig, GymnasiumSource, build_feature_domain
from richpref.domains.classic_control import MOUNTAIN_CAR
from richpref.experiments.demo import run_demo, summary

# Five features (progress, height, speed, effort, backwards) over 80 steps of engine force.
source = GymnasiumSource("MountainCarContinuous-v0", MOUNTAIN_CAR, horizon=20 if tiny() else 80)
domain = build_feature_domain(source, TINY if tiny() else FeatureDomainConfig())
print(f"{domain.delta_phi.shape[0]} queries, {len(domain.hypotheses)} hypotheses")
results = run_demo(
    num_queries=20 if not tiny() else 6, num_runs=20 if not tiny() else 4, domain=domain
)
print(summary(results))
