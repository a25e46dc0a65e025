"""Why rich volume removal's regret beats comparison-only at the quick scale, not at paper scale.

The two scales change two things: the domain (quick: 12 training environments, 500
hypotheses, 10 test situations; paper: 40, 2000, 40) and the run sizes (quick: 6 truths x 4
seeds x 30 queries; paper: 20 x 100 x 40). This script crosses them for the noisy preset's
``comparison`` and ``rich`` arms: the paper run's own results cut to the quick sizes, the
quick sizes run anew on the paper domain, and the paper-like sizes (20 truths x 25 seeds x 40
queries) on the quick domain.

Usage: ``python docs/paper-scale/quick_vs_paper.py PAPER_OUT ARTIFACTS``, where ``PAPER_OUT``
is the ``--out`` directory of ``richpref reproduce --scale paper`` and ``ARTIFACTS`` where its
artifacts are (the quick artifact is built there if absent). About 3 minutes.
"""

from __future__ import annotations

import dataclasses
import sys

import pandas as pd

from richpref.driving import artifact
from richpref.experiments.presets import Scale, domain_config, get_preset
from richpref.experiments.runner import execute, make_tasks
from richpref.experiments.storage import ResultStore

ARMS = ("comparison", "rich")


def regret_summary(results: pd.DataFrame, truths=None, seeds=None, last: int | None = None):
    """Per arm: regret after query ``last`` and averaged over the curve (per truth first)."""
    rows = results[results.arm.isin(ARMS)]
    if truths is not None:
        rows = rows[rows.truth.isin(list(truths))]
    if seeds is not None:
        rows = rows[rows.seed.isin(list(seeds))]
    if last is not None:
        rows = rows[rows.step <= last]
    out = {}
    for arm, group in rows.groupby("arm"):
        final = group[group.step == group.step.max()].groupby("truth")["regret"].mean().mean()
        curve = group.groupby("truth")["regret"].mean().mean()
        out[arm] = (final, curve, group[["truth", "seed"]].drop_duplicates().shape[0])
    return out


def run_noisy(scale: str, sizes: Scale, artifacts: str):
    """The noisy preset's two arms at ``sizes`` on the scale's domain."""
    spec = get_preset("noisy")
    spec = dataclasses.replace(spec, arms=tuple(a for a in spec.arms if a.name in ARMS))
    domain, directory, _ = artifact.load_or_build(domain_config(scale), artifacts)
    tasks = make_tasks(spec, sizes, domain, directory)
    return pd.concat([execute(task).measures for task in tasks]), domain


def main(paper_out: str, artifacts: str) -> None:
    """Prints the Markdown table."""
    paper = ResultStore(paper_out).read("noisy")
    paper_domain = artifact.load_or_build(domain_config("paper"), artifacts)[0]
    quick_sizes_on_paper, _ = run_noisy("paper", Scale(6, 4, 30), artifacts)
    paper_sizes_on_quick, quick_domain = run_noisy("quick", Scale(20, 25, 40), artifacts)
    settings = [
        ("paper domain, paper sizes (20 truths x 100 seeds, 40 queries)", regret_summary(paper)),
        (
            "paper domain, the paper run cut to 6 truths x 4 seeds, 30 queries",
            regret_summary(paper, paper_domain.truths[:6], range(4), 30),
        ),
        (
            "paper domain, quick sizes run anew (6 x 4, 30 queries)",
            regret_summary(quick_sizes_on_paper),
        ),
        ("quick domain, 20 truths x 25 seeds, 40 queries", regret_summary(paper_sizes_on_quick)),
        (
            "quick domain, the same cut to 6 truths x 4 seeds, 30 queries",
            regret_summary(paper_sizes_on_quick, quick_domain.truths[:6], range(4), 30),
        ),
    ]
    print("| setting | arm | regret after the last query | regret, curve mean | runs |")
    print("|---|---|---|---|---|")
    for label, summary in settings:
        for arm, (final, curve, runs) in summary.items():
            print(f"| {label} | {arm} | {final:.3f} | {curve:.3f} | {runs} |")


if __name__ == "__main__":
    main(*sys.argv[1:3])
