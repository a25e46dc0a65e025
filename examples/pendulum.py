"""Rich queries on Gymnasium's Pendulum-v1: build a pool, teach it simulated users, print measures.

Needs the extra: ``pip install 'richpref[gymnasium]'``. Run: ``python examples/pendulum.py``
(about two minutes; ``--tiny``: seconds).
"""

# --8<-- [start:example]
from _tiny import TINY, tiny

from richpref.domains import FeatureDomainConfig, GymnasiumSource, build_feature_domain
from richpref.domains.classic_control import PENDULUM
from richpref.experiments.demo import run_demo, summary

# The environment, and five features of its recorded trajectories (upright, spin, effort,
# jerk, lean: see richpref.domains.classic_control), over 40 steps of actions.
source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=10 if tiny() else 40)
domain = build_feature_domain(source, TINY if tiny() else FeatureDomainConfig())
print(f"{domain.delta_phi.shape[0]} queries, {len(domain.hypotheses)} hypotheses")

# Oracle and noisy simulated users answer comparison-only and rich queries.
results = run_demo(
    num_queries=20 if not tiny() else 6, num_runs=20 if not tiny() else 4, domain=domain
)
print(summary(results))
# --8<-- [end:example]
