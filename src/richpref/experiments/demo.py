"""The demo: oracle and noisy simulated users teaching the random toy domain.

The ``oracle`` and ``noisy`` presets' comparison-only and rich arms (volume removal), run by
the experiments' :func:`~richpref.experiments.runner.execute` on a toy domain instead of the
driving one; the four measures after every query.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from richpref.domains.domain import Domain
from richpref.experiments.presets import Arm, get_preset
from richpref.experiments.runner import Task, execute
from richpref.paper import MEASURES
from richpref.toy import ToyDomain, make_toy_domain

SUMMARY_MEASURES = ("close_mass", "map_alignment", "regret")
"""What :func:`summary` prints of each condition."""


def demo_conditions() -> list[Arm]:
    """The ``oracle`` and ``noisy`` presets' two volume-removal arms, named ``"noisy rich"`` etc."""
    return [
        dataclasses.replace(arm, name=f"{preset} {arm.name}")
        for preset in ("oracle", "noisy")
        for arm in get_preset(preset).arms
        if arm.name in ("comparison", "rich")
    ]


def run_demo(
    *,
    num_queries: int = 20,
    num_runs: int = 20,
    seed: int = 0,
    domain: ToyDomain | Domain | None = None,
    on_condition: Callable[[Arm], None] | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Runs every demo condition on the toy domain.

    Args:
        num_queries: answers per run.
        num_runs: runs per condition; run ``r`` teaches the domain's ground truth
            ``r % num_truths`` with seed ``seed + r // num_truths``.
        seed: seeds the domain (unless given) and the runs.
        domain: any built domain with ``hypotheses``, ``delta_phi``, ``test_features`` and
            ``truths`` (a toy, driving or :mod:`richpref.domains` one); a default toy domain
            from ``seed`` if omitted.
        on_condition: called after each condition finishes (for progress display).

    Returns:
        ``{condition name: {measure: (num_queries + 1, num_runs) array}}`` (row t: after t
        answers).
    """
    domain = domain or make_toy_domain(seed=seed)
    runs = np.arange(num_runs)
    truths = tuple(int(t) for t in domain.truths[runs % domain.truths.size])
    seeds = tuple(int(s) for s in seed + runs // domain.truths.size)
    results = {}
    for arm in demo_conditions():
        task = Task("demo", arm, truths, seeds, num_queries, artifact="", domain_hash="toy")
        table = execute(task, domain).measures  # rows ordered by step, then run
        results[arm.name] = {
            m: table[m].to_numpy().reshape(num_queries + 1, num_runs) for m in MEASURES
        }
        if on_condition is not None:
            on_condition(arm)
    return results


def summary(results: dict[str, dict[str, np.ndarray]], steps=(0, 5, 10, 20)) -> str:
    """A plain-text table of :func:`run_demo`'s results: each condition's mean measures.

    Args:
        results: what :func:`run_demo` returns.
        steps: the query counts to show (those beyond the runs' length are left out).

    Returns:
        One line per condition: close mass, MAP alignment and regret after each of ``steps``
        queries (means over the runs), e.g. ``close_mass 0.03/0.75/1.00``.
    """
    lines = []
    for condition, measures in results.items():
        last = measures[MEASURES[0]].shape[0] - 1
        shown = [s for s in steps if s <= last]
        cells = "  ".join(
            f"{m} " + "/".join(f"{np.nanmean(measures[m][s]):.3f}" for s in shown)
            for m in SUMMARY_MEASURES
        )
        lines.append(f"{condition:18s} {cells}")
    runs = next(iter(results.values()))[MEASURES[0]].shape[1] if results else 0
    header = f"mean over {runs} runs, after {'/'.join(map(str, shown))} queries:"
    return "\n".join([header, *lines])
