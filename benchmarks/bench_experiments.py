"""Benchmark: the ``noisy`` preset at paper scale with the local executor (issue 4's target).

20 ground truths x 100 seeds x 2 query types (the volume-removal arms) x 40 queries = 160,000
learner steps on the default ~6000-query, 2000-hypothesis artifact. The artifact is built (or
found) under ``--artifacts`` first and not timed.

Usage: ``python benchmarks/bench_experiments.py [--artifacts DIR] [--workers 2] [--arms all]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import tempfile
import time
from pathlib import Path

from _machine import machine
from richpref.experiments import presets
from richpref.experiments.executors import run_tasks
from richpref.experiments.runner import make_tasks
from richpref.experiments.simulate import load_domain
from richpref.experiments.storage import ResultStore


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--executor", default="process")
    parser.add_argument("--arms", choices=["vr", "all"], default="vr")
    parser.add_argument("--runs-per-task", type=int, default=100)
    args = parser.parse_args()
    print(json.dumps(machine()), flush=True)
    domain, directory = load_domain("paper", args.artifacts)
    preset = presets.get_preset("noisy")
    if args.arms == "vr":
        preset = dataclasses.replace(preset, arms=preset.arms[:2])
    scale = preset.scale("paper")
    tasks = make_tasks(preset, scale, domain, directory, runs_per_task=args.runs_per_task)
    out = Path(tempfile.mkdtemp())
    start = time.perf_counter()
    summary = run_tasks(tasks, ResultStore(out), executor=args.executor, workers=args.workers)
    wall = time.perf_counter() - start
    steps = sum(len(t.truths) for t in tasks) * scale.num_queries
    print(
        json.dumps(
            {
                "date": time.strftime("%Y-%m-%d"),
                "arms": [arm.name for arm in preset.arms],
                "tasks": summary.computed,
                "learner_steps": steps,
                "wall_s": wall,
                "ms_per_step": wall / steps * 1e3,
                "executor": args.executor,
                "workers": args.workers,
            },
            indent=2,
        )
    )
    shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
