"""Rich queries on a Gymnasium environment: build a small pool, teach it, print the measures.

Any Gymnasium environment with a bounded action space becomes a richpref domain once it has a
feature function (here the ones of ``richpref.domains.classic_control``; write your own as a
``FeatureSet`` of the recorded trajectory). This script builds a pool of queries for
``Pendulum-v1`` (or ``MountainCarContinuous-v0``, or the MuJoCo arm ``Reacher-v5`` with
``richpref.domains.mujoco``'s features), lets simulated users answer comparison-only
and rich queries (an oracle, beta = inf, and a noisy one at the paper's pilot betas), and
prints the paper's four measures after each block of queries.

Usage::

    pip install 'richpref[gymnasium]'   # or 'richpref[mujoco]' for the reacher
    python examples/gymnasium_classic_control.py [--env pendulum|mountain-car|reacher] [--tiny]

``--tiny`` builds a very small domain (seconds; the test suite runs it).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from richpref.domains import FeatureDomainConfig, GymnasiumSource, build_feature_domain
from richpref.domains.classic_control import MOUNTAIN_CAR, PENDULUM
from richpref.domains.mujoco import REACHER, REACHER_CONFIG, REACHER_HORIZON
from richpref.experiments.demo import run_demo

ENVIRONMENTS = {
    "pendulum": ("Pendulum-v1", PENDULUM, 40),
    "mountain-car": ("MountainCarContinuous-v0", MOUNTAIN_CAR, 80),
    "reacher": ("Reacher-v5", REACHER, REACHER_HORIZON),  # needs richpref[mujoco]
}
DEFAULT_CONFIGS = {"reacher": REACHER_CONFIG}
"""Each environment's default size (FeatureDomainConfig() unless named here)."""
TINY = FeatureDomainConfig(
    num_train_situations=4,
    num_test_situations=2,
    num_hypotheses=30,
    num_truths=4,
    num_plausible=5,
    scale_samples=8,
)


def main(argv: list[str] | None = None) -> dict:
    """Builds the domain, runs the conditions, prints the measures; returns the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=sorted(ENVIRONMENTS), default="pendulum")
    parser.add_argument("--tiny", action="store_true", help="a very small domain (seconds)")
    parser.add_argument("--queries", type=int, default=20)
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    env_id, features, horizon = ENVIRONMENTS[args.env]
    source = GymnasiumSource(env_id, features, horizon=horizon)
    config = TINY if args.tiny else DEFAULT_CONFIGS.get(args.env, FeatureDomainConfig())
    began = time.perf_counter()
    domain = build_feature_domain(source, config)
    print(
        f"{env_id}: {domain.delta_phi.shape[0]} queries, {len(domain.hypotheses)} hypotheses, "
        f"{len(domain.test_situations)} test situations, built in "
        f"{time.perf_counter() - began:.1f} s"
    )
    for name in domain.feature_names:
        print(f"  {name}: {source.feature_descriptions[name]}")
    queries = min(args.queries, domain.delta_phi.shape[0])
    results = run_demo(num_queries=queries, num_runs=args.runs, seed=args.seed, domain=domain)
    steps = sorted({0, queries // 4, queries // 2, queries})
    print(f"\nmean over {args.runs} runs, after {', '.join(map(str, steps))} queries:")
    for condition, measures in results.items():
        row = "  ".join(
            f"{m} " + "/".join(f"{np.nanmean(measures[m][s]):.3f}" for s in steps)
            for m in ("close_mass", "map_alignment", "regret")
        )
        print(f"  {condition:18s} {row}")
    return results


if __name__ == "__main__":
    main()
