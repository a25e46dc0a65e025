"""The fixed- vs online-beta table of BENCHMARKS.md from a `richpref simulate beta_online` run.

For each user's beta (0.5x, 1x, 2x the pilot's) and measure, after the last query: the fixed
and the online learner's mean and standard error over runs, their difference and Welch's
p-value.

Usage: ``python benchmarks/beta_online_table.py RUNS_DIR`` (the ``--out`` of the simulation).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
from scipy import stats


def table(runs: Path) -> pd.DataFrame:
    """One row per (user's beta, measure); see the module docstring."""
    shards = sorted((runs / "results" / "beta_online").glob("*.parquet"))
    if not shards:
        raise SystemExit(f"no beta_online results under {runs}/results/beta_online.")
    data = pd.concat(pd.read_parquet(shard) for shard in shards)
    last = data[data.step == data.step.max()]
    rows = []
    for factor in ("0.5", "1", "2"):
        fixed = last[last.arm == f"user-{factor}x-fixed"]
        online = last[last.arm == f"user-{factor}x-online"]
        for measure in ("close_mass", "map_alignment", "regret"):
            test = stats.ttest_ind(online[measure], fixed[measure], equal_var=False)
            rows.append(
                {
                    "user_x_pilot": factor,
                    "measure": measure,
                    "runs": len(fixed),
                    "fixed": fixed[measure].mean(),
                    "fixed_se": fixed[measure].sem(),
                    "online": online[measure].mean(),
                    "online_se": online[measure].sem(),
                    "online_minus_fixed": online[measure].mean() - fixed[measure].mean(),
                    "p_welch": test.pvalue,
                }
            )
    return pd.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path)
    print(table(parser.parse_args().runs).round(4).to_string(index=False))


if __name__ == "__main__":
    main()
