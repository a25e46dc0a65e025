"""Benchmark: building and loading the default driving artifact (issue 3's targets).

Reports the wall time of each stage of ``build_domain`` (default config: 40 training
environments x 19 plausible rewards, 2000 hypotheses x 40 test situations), optimisations per
second, the time to save and load the artifact, and the optimality gap of the default
optimiser against a long, many-restart reference solve on a sample of regret problems.

The reference solve: 32 starts chosen from 4096 random sequences, 100 L-BFGS iterations
each, every one converged by projected Newton with no tolerance (60 iterations). The same
sample is also solved by the optimiser as it was before convergence was added (best 4 of
512, 20 L-BFGS iterations, no Newton stage), so the two gaps come from one run.

Usage: ``python benchmarks/bench_pool.py [--out DIR] [--gap-sample 256]``.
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

from _machine import machine
from richpref.driving import artifact
from richpref.driving.optimizer import optimize_trajectories
from richpref.driving.pool import DomainConfig, build_domain


def _quantiles(gap: np.ndarray) -> dict[str, float]:
    """Median, 90th and 99th percentile and maximum of a gap (reference minus ours)."""
    return {
        "median": float(np.median(gap)),
        "p90": float(np.quantile(gap, 0.9)),
        "p99": float(np.quantile(gap, 0.99)),
        "max": float(gap.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="keep the artifact here")
    parser.add_argument("--gap-sample", type=int, default=256)
    args = parser.parse_args()
    print(json.dumps(machine()), flush=True)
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
    situations = (thetas, test.starts[s], test.other_states[s], config.world)
    reference = optimize_trajectories(
        *situations,
        num_restarts=32,
        num_samples=4096,
        iterations=100,
        polish_restarts=32,
        polish_steps=60,
        tolerance=0.0,
        seed=123,
    )
    fixed = optimize_trajectories(
        *situations, num_restarts=4, num_samples=512, iterations=20, polish_steps=0, seed=7
    )
    ours = np.einsum("pd,pd->p", thetas, domain.test_features[h, s] * domain.scale * domain.norm)
    scale = np.abs(reference.reward).mean()
    gap = (reference.reward - ours) / scale
    fixed_gap = (reference.reward - fixed.reward) / scale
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
        "gap_sample": int(args.gap_sample),
        "reference_mean_abs_reward": float(scale),
        "relative_gap": _quantiles(gap),
        "within_1e-4_fraction": float(np.mean(gap <= 1e-4)),
        "fixed_iterations_relative_gap": _quantiles(fixed_gap),
        "fixed_iterations_within_1e-4_fraction": float(np.mean(fixed_gap <= 1e-4)),
        "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    }
    print(json.dumps(report, indent=2))
    if args.out is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
