"""The statistics table as Markdown: written for people (``stats.md``), and read back.

:func:`to_markdown` writes :func:`~richpref.experiments.statistics.analyze`'s table with each
test the way the paper writes it (:func:`format_p`); :func:`from_markdown` reads a committed
``stats.md`` back into a table the claims can judge, recomputing each p-value from its F and
degrees of freedom. Kept apart from the tests themselves so that the two directions of the
format sit together.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd

UNIT_PLURALS = {"truth": "truths", "domain": "domains", "run": "runs"}
"""How tables and verdicts name a number of units (``5/20 truths``)."""


def format_p(p: float) -> str:
    """``p`` the way the paper writes it (``< .0001``, ``= .02``)."""
    if not np.isfinite(p):
        return "n/a"
    if p < 1e-4:
        return "< .0001"
    if p < 0.001:
        return "< .001"
    if p < 0.01:
        return "< .01"
    return f"= {p:.2f}".replace("0.", ".")


NOTE = (
    "*Truth level* is the test the claims are judged by: the paired t-test over ground truths "
    "of each truth's mean (over its seeds and the learning curve), as F(1, truths - 1); with "
    "several domain draws, over domains. *Mixed model (rows)* is the paper's test: every (run, "
    "query count) row counts as an observation, so its p-values are optimistic. *Per-run "
    "model* fits one row per run (ground truth as random effect): it still counts the seeds "
    "of one truth as independent. *RM ANOVA* is the repeated-measures ANOVA on per-truth "
    "means (equal to the truth-level test in a balanced design)."
)


def to_markdown(stats: pd.DataFrame, note: bool = True) -> str:
    """A Markdown table of :func:`analyze`'s output, with :data:`NOTE` under it if ``note``."""
    lines = [
        "| preset | measure | arm a | arm b | mean a | mean b | final a | final b | "
        "mixed model (rows) | per-run model | RM ANOVA | truth level |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in stats.itertuples():
        mixed = f"F(1,{row.df2}) = {row.F:.2f}, p {format_p(row.p)}"
        per_run = (
            f"F(1,{row.df_runs}) = {row.F_runs:.2f}, p {format_p(row.p_runs)}"
            if np.isfinite(row.F_runs)
            else "n/a"
        )
        anova = (
            f"F({row.anova_df1:.0f},{row.anova_df2:.0f}) = {row.anova_F:.2f}, "
            f"p {format_p(row.anova_p)}"
            if np.isfinite(row.anova_F)
            else "n/a"
        )
        lines.append(
            f"| {row.preset} | {row.measure} | {row.arm_a} | {row.arm_b} | {row.mean_a:.4g} | "
            f"{row.mean_b:.4g} | {row.final_a:.4g} | {row.final_b:.4g} | {mixed} | {per_run} | "
            f"{anova} | {unit_text(row)} |"
        )
    if note:
        lines += ["", NOTE]
    return "\n".join(lines) + "\n"


def unit_text(row) -> str:
    """The judge's test of a stats row (truths, domains or runs): ``F(1,19) = 13.10, p < .01``."""
    if not np.isfinite(getattr(row, "p_units", math.nan)):
        return "n/a"
    unit = UNIT_PLURALS.get(row.unit, "truths")
    return (
        f"F(1,{row.df_units}) = {row.F_units:.2f}, p {format_p(row.p_units)} "
        f"({row.wins_units}/{row.units} {unit} b > a, {row.below_units} b < a)"
    )


_TEST = re.compile(
    r"F\((\d+),(\d+)\) = ([\w.]+), p (.+?)"
    r"(?: \((\d+)/(\d+) (truths|domains|runs) b > a(?:, (\d+) b < a)?\))?"
)


def _read_p(text: str) -> float:
    """A p-value as :func:`format_p` wrote it, as a value inside its interval (NaN for n/a)."""
    text = text.strip()
    if text == "n/a":
        return math.nan
    bounds = {"< .0001": 5e-5, "< .001": 5e-4, "< .01": 5e-3}
    return bounds[text] if text in bounds else float(text.removeprefix("= "))


def _p_from(f: float, df: int, written: str) -> float:
    """The p-value of ``F(1, df) = f``, recomputed: the written one is rounded (``= .05``)."""
    from scipy.stats import f as f_dist

    if np.isfinite(f) and df > 0:
        return float(f_dist.sf(f, 1, df))
    return _read_p(written)


def from_markdown(text: str) -> pd.DataFrame:
    """A ``stats.md`` written by :func:`to_markdown`, back as a table the claims can judge.

    For re-judging committed statistics whose raw results are not at hand. Each p-value is
    recomputed from its F and degrees of freedom (the written one is rounded: ``= .05`` may be
    .048); where there is no F it comes back inside the interval written (``< .0001``: 5e-5).
    Tables written before the *truth level* column take the *RM ANOVA* column as the
    truth-level test: the arm effect of the repeated-measures ANOVA on per-truth means is the
    paired test over truths in a balanced design (the counts of truths where b > a and b < a
    are then unknown: -1).

    Raises:
        ValueError: for a line of the table that is not in the format.
    """
    lines = [line for line in text.splitlines() if line.startswith("| ")]
    if not lines:
        raise ValueError("no statistics table in the text.")
    header = [c.strip() for c in lines[0].strip("|").split(" | ")]
    rows = []
    for line in lines[1:]:  # the separator line starts with "|-"
        cells = dict(zip(header, (c.strip() for c in line.strip("|").split(" | ")), strict=True))
        row = {
            "preset": cells["preset"],
            "measure": cells["measure"],
            "arm_a": cells["arm a"],
            "arm_b": cells["arm b"],
            **{k: float(cells[k.replace("_", " ")]) for k in ("mean_a", "mean_b")},
            **{k: float(cells[k.replace("_", " ")]) for k in ("final_a", "final_b")},
        }
        for column, prefix in (("mixed model (rows)", ""), ("per-run model", "_runs")):
            match = _TEST.fullmatch(cells[column])
            if match is None and cells[column] != "n/a":
                raise ValueError(f"unreadable test {cells[column]!r} in {line!r}.")
            df2, f, p = (
                (match.group(2), match.group(3), match.group(4)) if match else (0, "nan", "n/a")
            )
            row |= {f"F{prefix}": float(f), f"p{prefix}": _p_from(float(f), int(df2), p)}
            row["df2" if not prefix else "df_runs"] = int(df2)
        unit = cells.get("truth level", cells["RM ANOVA"])
        match = _TEST.fullmatch(unit)
        if match is None and unit != "n/a":
            raise ValueError(f"unreadable test {unit!r} in {line!r}.")
        if match:
            df, f = int(match.group(2)), float(match.group(3))
            p = _p_from(f, df, match.group(4))
            wins = int(match.group(5)) if match.group(5) else -1
            below = int(match.group(8)) if match.group(8) else -1
            plurals = {plural: unit for unit, plural in UNIT_PLURALS.items()}
            kind = plurals.get(match.group(7), "truth")
        else:
            df, f, p, wins, below, kind = 0, math.nan, math.nan, -1, -1, "truth"
        row |= {
            "unit": kind,
            "units": df + 1,
            "df_units": df,
            "F_units": f,
            "p_units": p,
            "wins_units": wins,
            "below_units": below,
            "effect_units": row["mean_b"] - row["mean_a"],  # balanced: the mean over truths
        }
        rows.append(row)
    return pd.DataFrame(rows)
