"""Reproducing the paper's simulations from Python, on a Dask cluster.

What ``richpref reproduce --scheduler ADDRESS`` does, step by step: start (or join) a Dask
cluster, run presets on it, and analyse what they stored. Each run's results are Parquet
shards written as its task finishes, so an interrupted script computes only what is missing
when run again. Needs ``pip install 'richpref[experiments]'``. Run:

- ``python examples/reproduce.py``: the ``oracle`` and ``noisy`` presets at the quick scale
  on a local two-worker cluster (about ten minutes on two cores);
- ``python examples/reproduce.py --scale paper --scheduler tcp://HOST:8786``: at the
  paper's scale on a running cluster (every worker needs richpref and the artifact folder on
  a shared file system);
- ``--tiny``: seconds, the oracle preset's few runs on a very small driving domain (what the
  tests run).
"""

import argparse
from pathlib import Path

# --8<-- [start:example]
from distributed import LocalCluster

from richpref.driving.pool import DomainConfig, OptimizerConfig
from richpref.experiments.report import analyze
from richpref.experiments.simulate import simulate

TINY_DOMAIN = DomainConfig(
    num_train_envs=4,
    num_test_envs=2,
    test_starts_per_env=2,
    num_hypotheses=30,
    num_plausible=6,
    num_truths=5,
    min_plausible_fraction=0.75,
    scale_samples=200,
    optimizer=OptimizerConfig(num_restarts=2, num_samples=128, iterations=10),
)
"""35 queries and 30 hypotheses: a driving domain that builds in seconds."""


def reproduce(scale, out, artifacts, scheduler=None, tiny=False):
    """Runs the presets on a Dask cluster (a local one without ``scheduler``), then analyses."""
    presets = ["oracle"] if tiny else ["oracle", "noisy"]
    sizes = {"num_truths": 2, "seeds_per_truth": 1, "num_queries": 4} if tiny else None
    local = None
    if scheduler is None:  # two worker processes on this machine, one thread each
        local = LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0")
        scheduler = local.scheduler_address
    try:
        for preset in presets:
            table, summary = simulate(
                preset,
                scale,
                out,
                artifacts=artifacts,  # the driving domain is built once, then loaded
                domain=TINY_DOMAIN if tiny else None,  # None: the scale's own domain
                executor="dask",
                scheduler=scheduler,
                sizes_override=sizes,
            )
            done = f"{summary.computed} tasks run, {summary.skipped} already stored"
            print(f"{preset}: {done}, {len(table)} rows")
    finally:
        if local is not None:
            local.close()
    return analyze(out)  # statistics, figures, the claims judged, report.md


# --8<-- [end:example]

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", default="quick", choices=("quick", "paper"))
    parser.add_argument("--scheduler", help="a running Dask scheduler's address")
    parser.add_argument("--out", type=Path, default=Path("runs"))
    parser.add_argument("--artifacts", type=Path, help="default: OUT/artifacts")
    parser.add_argument("--tiny", action="store_true")
    args = parser.parse_args()
    # --8<-- [start:run]
    analysis = reproduce(
        args.scale, args.out, args.artifacts or args.out / "artifacts", args.scheduler, args.tiny
    )
    print(f"wrote {analysis.report} and {len(analysis.figures)} figures")
    import pandas as pd

    verdicts = pd.read_csv(analysis.claims_csv).reproduces.value_counts()
    print("the paper's claims:", ", ".join(f"{n} {verdict}" for verdict, n in verdicts.items()))
    # --8<-- [end:run]
