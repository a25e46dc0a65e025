"""Benchmark: start-up with and without JAX's persistent compilation cache (issue 23 §3).

Each case runs in a new process, as a ``reproduce`` worker or a restarted server does:

* ``domain build``: ``richpref pool build`` of a tiny driving domain (the trajectory
  optimiser's compilation dominates it);
* ``streamed scorer``: a :class:`~richpref.learning.PoolScorer` whose table does not fit its
  memory budget, built and asked for one step's scores (the fused kernel's compilation).

For each case and repeat: one process with the cache off (``RICHPREF_JAX_CACHE=off``), one
with an empty cache directory (it fills it: cold) and one more on that directory (warm). The
medians over repeats and the warm/off ratio are printed as a Markdown table.

Usage: ``python benchmarks/bench_startup.py [--repeats 3]``. Run it alone: it measures wall
time, which other work on the machine inflates.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _machine import machine

TINY = {
    "num_train_envs": 8,
    "num_test_envs": 1,
    "test_starts_per_env": 2,
    "num_hypotheses": 40,
    "num_plausible": 8,
    "num_truths": 6,
    "min_plausible_fraction": 0.6,
    "scale_samples": 100,
    "optimizer": {"num_restarts": 1, "num_samples": 64, "iterations": 5},
}

SCORER = """
import numpy as np
import richpref.driving  # turns the cache on, as every richpref process that compiles does
from richpref.learning import ObservationModel, PoolScorer
rng = np.random.default_rng(0)
hypotheses = rng.normal(size=(2000, 7))
hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
pool = rng.normal(size=(3000, 7)) / 3
model = ObservationModel("rich", beta_c=5.65, beta_f=2.5)
scorer = PoolScorer(hypotheses, pool, model, "information_gain", memory_budget=1)
assert not scorer.cached
scorer.scores(np.full((1, 2000), 1 / 2000))
"""


def _run(command: list[str], cache: str, folder: Path) -> float:
    """Seconds ``command`` takes in a new process with ``RICHPREF_JAX_CACHE=cache``."""
    env = os.environ | {"RICHPREF_JAX_CACHE": cache}
    began = time.perf_counter()
    subprocess.run(command, env=env, cwd=folder, check=True, capture_output=True)
    return time.perf_counter() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps(machine()))
    richpref = str(Path(sys.executable).with_name("richpref"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "tiny.json").write_text(json.dumps(TINY))
        cases = {
            "domain build (tiny driving domain)": lambda k: [
                richpref,
                "pool",
                "build",
                "--config",
                "tiny.json",
                "--out",
                f"out-{k}",
            ],
            "streamed scorer (2000 hypotheses, first step)": lambda k: [
                sys.executable,
                "-c",
                SCORER,
            ],
        }
        for name, command in cases.items():
            times: dict[str, list[float]] = {"off": [], "cold": [], "warm": []}
            for k in range(args.repeats):
                cache = str(folder / f"cache-{name[:6]}-{k}")
                times["off"].append(_run(command(f"off{k}"), "off", folder))
                times["cold"].append(_run(command(f"cold{k}"), cache, folder))
                times["warm"].append(_run(command(f"warm{k}"), cache, folder))
            median = {key: statistics.median(values) for key, values in times.items()}
            rows.append((name, median))
            print(name, {key: [round(v, 2) for v in values] for key, values in times.items()})
    print()
    print("| case | no cache | cold cache | warm cache (the next process) | warm / no cache |")
    print("|---|---|---|---|---|")
    for name, m in rows:
        print(
            f"| {name} | {m['off']:.1f} s | {m['cold']:.1f} s | {m['warm']:.1f} s | "
            f"{m['warm'] / m['off']:.2f} |"
        )


if __name__ == "__main__":
    main()
