"""Benchmark: Gymnasium domains built by richpref.domains, and what rich queries buy there.

For each demonstrated environment (``Pendulum-v1``, ``MountainCarContinuous-v0`` with the
feature sets of :mod:`richpref.domains.classic_control`; the MuJoCo arm ``Reacher-v5`` with
:mod:`richpref.domains.mujoco`'s) this builds the domain at its default size
(:class:`~richpref.domains.FeatureDomainConfig`: 10 training and 6 test situations, 200
hypotheses, 8 plausible rewards; the reacher: 5 test situations, 100 hypotheses; trajectories
by the cross-entropy method) and at the tests' tiny size, and times both; then simulated users
(an oracle, beta = inf, and the paper's pilot noise) answer 20 comparison-only or rich
queries chosen by volume removal (:func:`richpref.experiments.demo.run_demo`, ``--runs``
runs per condition), and the mean close mass (also after 5 and 10 queries), MAP alignment and
regret after 20 queries are printed, with a Welch test of rich vs comparison-only close mass.

Usage: ``python benchmarks/bench_domains.py [--runs 40] [--env pendulum mountain-car reacher]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from _machine import machine

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))  # for _tiny.TINY


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--queries", type=int, default=20)
    parser.add_argument("--env", nargs="+", default=["pendulum", "mountain-car", "reacher"])
    args = parser.parse_args()
    print(json.dumps(machine()), flush=True)

    from _tiny import TINY
    from scipy import stats

    from richpref.domains import FeatureDomainConfig, GymnasiumSource, build_feature_domain
    from richpref.domains.classic_control import MOUNTAIN_CAR, PENDULUM
    from richpref.domains.mujoco import REACHER, REACHER_CONFIG, REACHER_HORIZON
    from richpref.experiments.demo import run_demo

    environments = {  # the examples' environments, features, horizons and default sizes
        "pendulum": ("Pendulum-v1", PENDULUM, 40, FeatureDomainConfig()),
        "mountain-car": ("MountainCarContinuous-v0", MOUNTAIN_CAR, 80, FeatureDomainConfig()),
        "reacher": ("Reacher-v5", REACHER, REACHER_HORIZON, REACHER_CONFIG),
    }

    report = {}
    for name in args.env:
        env_id, features, horizon, default = environments[name]
        source = GymnasiumSource(env_id, features, horizon=horizon)
        row = {"horizon": horizon}
        for size, config in (("tiny", TINY), ("default", default)):
            began = time.perf_counter()
            domain = build_feature_domain(source, config)
            row[f"build_{size}_s"] = time.perf_counter() - began
            row[f"pool_{size}"] = int(domain.delta_phi.shape[0])
        results = run_demo(num_queries=args.queries, num_runs=args.runs, domain=domain)
        for condition, measures in results.items():
            row[condition] = {
                m: float(np.nanmean(measures[m][-1]))
                for m in ("close_mass", "map_alignment", "regret")
            }
            steps = [s for s in (5, 10) if s < args.queries]
            for step in steps:  # the curve on the way there (oracles are often exact by 20)
                row[condition][f"close_mass@{step}"] = float(measures["close_mass"][step].mean())
        for users in ("oracle", "noisy"):
            rich = results[f"{users} rich"]["close_mass"][-1]
            comparison = results[f"{users} comparison"]["close_mass"][-1]
            row[f"{users}_rich_minus_comparison_close_mass"] = float(
                rich.mean() - comparison.mean()
            )
            row[f"{users}_welch_p"] = float(
                stats.ttest_ind(rich, comparison, equal_var=False).pvalue
            )
        report[env_id] = row
        print(env_id, json.dumps(row), flush=True)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
