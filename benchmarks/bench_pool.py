"""Benchmark: building and loading the default driving artifact (issue 3's targets).

Reports the wall time of each stage of ``build_domain`` (default config: 40 training
environments x 19 plausible rewards, 2000 hypotheses x 40 test situations), optimisations per
second, the time to save and load the artifact, and the optimality gap of the default
optimiser against a long, many-restart reference solve on a sample of regret problems.

Usage: ``python benchmarks/bench_pool.py [--out DIR] [--gap-sample 200]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from richpref.driving import artifact
from richpref.driving.optimizer import optimize_trajectories
from richpref.driving.pool import DomainConfig, build_domain


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="keep the artifact here")
    parser.add_argument("--gap-sample", type=int, default=200)
    args = parser.parse_args()
    config = DomainConfig()
    marks: dict[str, float] = {}
    start = time.perf_counter()

    def progress(stage: str, done: int, total: int) -> None:
        marks[stage] = time.perf_counter() - start

    domain = build_domain(config, progress)
    build = time.perf_counter() - start
    num_h, num_s = domain.test_features.shape[:2]
    root = args.out or Path(tempfile.mkdtemp())
    target = root / "bench-artifact"
    shutil.rmtree(target, ignore_errors=True)
    t = time.perf_counter()
    artifact.save(domain, target)
    save_s = time.perf_counter() - t
    t = time.perf_counter()
    artifact.load(target)
    load_s = time.perf_counter() - t

    # Optimality gap against a long reference solve, on a sample of regret problems.
    rng = np.random.default_rng(0)
    h = rng.integers(num_h, size=args.gap_sample)
    s = rng.integers(num_s, size=args.gap_sample)
    thetas = domain.hypotheses[h] / domain.scale
    test = domain.test
    reference = optimize_trajectories(
        thetas,
        test.starts[s],
        test.other_states[s],
        config.world,
        num_restarts=32,
        num_samples=4096,
        iterations=100,
        seed=123,
    )
    ours = np.einsum("pd,pd->p", thetas, domain.test_features[h, s] * domain.scale * domain.norm)
    gap = reference.reward - ours
    scale = np.abs(reference.reward).mean()
    report = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()} {platform.python_version()}",
        "build_s": build,
        "stage_end_s": marks,
        "num_queries": int(domain.delta_phi.shape[0]),
        "regret_optimizations": int(num_h * num_s),
        "regret_opt_per_s": num_h * num_s / (build - marks["plausible rewards"]),
        "save_s": save_s,
        "load_s": load_s,
        "artifact_mib": sum(f.stat().st_size for f in target.iterdir()) / 2**20,
        "gap_median": float(np.median(gap)),
        "gap_p90": float(np.quantile(gap, 0.9)),
        "gap_max": float(gap.max()),
        "ours_better_or_equal_fraction": float(np.mean(gap <= 1e-6)),
        "reference_mean_abs_reward": float(scale),
        "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    }
    print(json.dumps(report, indent=2))
    if args.out is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
