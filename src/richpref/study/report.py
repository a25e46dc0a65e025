"""The user study's report: the analysis as Markdown, a figure, and files on disk.

:func:`write` saves every table of a :class:`~richpref.study.analysis.StudyAnalysis` as CSV,
``study_report.md`` (:func:`to_markdown`) and the figure (:func:`figure`). Blocks are named
by the analysis's :class:`~richpref.study.analysis.Contrast`, never here.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from richpref import paper
from richpref.experiments.figures import save
from richpref.experiments.statistics import format_p
from richpref.learning.beta import DEFAULT_GRID
from richpref.study.analysis import (
    LIKERT_RANGE,
    LOWER,
    PAPER_CONTRAST,
    UNIDENTIFIED,
    UPPER,
    StudyAnalysis,
    likert_error_bars,
)

TREATMENT_COLOR, BASELINE_COLOR = "#1f77b4", "#ff7f0e"
PAPER_SHARE = " (the paper: 74 %)"
"""The paper's share of validation choices for the rich block, quoted beside ours."""


def format_beta(value: float, at_bound: str = "") -> str:
    """A beta for the report: ``≥ 100`` / ``≤ 0.01`` at a grid bound, ``n/a`` when NaN."""
    if at_bound == UNIDENTIFIED or pd.isna(value):
        return "n/a"
    if at_bound == UPPER:
        return f"≥ {value:g}"
    if at_bound == LOWER:
        return f"≤ {value:g}"
    return f"{value:.2f}"


def _median_beta(values: pd.Series, at_bound: pd.Series) -> str:
    """The median, as a bound when half or more of the estimates are at one bound."""
    known = values[at_bound != UNIDENTIFIED].dropna()
    bounds = at_bound[at_bound != UNIDENTIFIED]
    if known.empty:
        return "n/a"
    median = float(known.median())
    # Values at the upper bound are truly >= it, so the true median is >= this one (exact
    # while fewer than half are censored, since the middle values are then interior).
    upper, lower = (
        (bounds == UPPER).sum() * 2 >= len(known),
        (bounds == LOWER).sum() * 2 >= len(known),
    )
    if upper and lower:  # half at each bound: the median could be anything between
        return "n/a"
    if upper:
        return f"≥ {median:.2f}"
    if lower:
        return f"≤ {median:.2f}"
    return f"{median:.2f}"


def figure(analysis: StudyAnalysis) -> Figure:
    """Validation ratings by method, choices per participant, post-study means, betas."""
    fig = Figure(figsize=(13, 3.6))
    axes = fig.subplots(1, 4)
    likert = analysis.likert
    x = np.arange(len(likert))
    contrast = analysis.contrast
    for offset, block, color in (
        (-0.2, contrast.treatment, TREATMENT_COLOR),
        (0.2, contrast.baseline, BASELINE_COLOR),
    ):
        mean = likert[f"mean_{block}"].to_numpy(dtype=float)
        low, high = likert_error_bars(mean, likert[f"std_{block}"].to_numpy(dtype=float))
        yerr = np.nan_to_num(np.vstack([mean - low, high - mean]))
        axes[0].bar(x + offset, mean, 0.4, yerr=yerr, capsize=3, label=block, color=color)
    axes[0].set_xticks(x, likert["item"])
    axes[0].set_ylim(*LIKERT_RANGE)
    axes[0].set_ylabel(f"mean ± sd, clipped to {LIKERT_RANGE[0]} to {LIKERT_RANGE[1]}", fontsize=8)
    axes[0].set_title("Validation ratings (Table 1)", fontsize=9)
    axes[0].legend(
        fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncols=2, frameon=False
    )
    choices = analysis.choices
    share = f"share_{contrast.treatment}"
    axes[1].bar(np.arange(len(choices)), choices[share], color=TREATMENT_COLOR)
    axes[1].axhline(0.5, color="grey", lw=1, ls="--")
    axes[1].set_ylim(0, 1)
    axes[1].set_xticks(np.arange(len(choices)), choices["participant"], rotation=90, fontsize=6)
    axes[1].set_title(f"Share of validation choices for {contrast.treatment}", fontsize=9)
    post = analysis.post
    low, high = likert_error_bars(post["mean"], post["sd"])
    mean = post["mean"].to_numpy(dtype=float)
    yerr = np.nan_to_num(np.vstack([mean - low, high - mean]))  # no bar without an sd
    axes[2].bar(np.arange(len(post)), mean, yerr=yerr, color="#2ca02c", capsize=3)
    axes[2].set_xticks(np.arange(len(post)), post["item"])
    axes[2].set_ylim(*LIKERT_RANGE)
    axes[2].set_ylabel(f"mean ± sd, clipped to {LIKERT_RANGE[0]} to {LIKERT_RANGE[1]}", fontsize=8)
    axes[2].set_title("Post-study items (the protocol's questionnaire)", fontsize=9)
    betas = analysis.betas
    if not betas.empty:
        names = contrast.beta_estimates()
        labels = [f"βc {block[:5]}." for block in contrast.blocks] + ["βf"]
        bounds = {UPPER: float(DEFAULT_GRID[-1]), LOWER: float(DEFAULT_GRID[0])}
        for k, name in enumerate(names, start=1):
            at = betas.get(f"{name}_at_bound", pd.Series("", index=betas.index)).fillna("")
            values = betas[name].astype(float)
            interior = values[(at == "") & values.notna()]
            if len(interior):  # the estimates the grid pins down, as a box
                axes[3].boxplot([interior], positions=[k], widths=0.5)
            # An estimate at a grid bound is only a bound: drawn as an arrow at the bound
            # (pointing past it) with its count, never as a point inside the box.
            for side, marker in ((UPPER, "^"), (LOWER, "v")):
                count = int((at == side).sum())
                if count:
                    axes[3].plot([k], [bounds[side]], marker=marker, color="#d62728", ms=9)
                    axes[3].annotate(
                        f"{count}",
                        (k, bounds[side]),
                        textcoords="offset points",
                        xytext=(8, -3),
                        fontsize=8,
                        color="#d62728",
                    )
        axes[3].set_xticks(range(1, len(names) + 1), labels)
        for bound in bounds.values():
            axes[3].axhline(bound, color="grey", lw=1, ls=":")
        axes[3].set_yscale("log")
        axes[3].set_xlim(0.5, len(names) + 0.5)
        axes[3].set_ylabel("β (dotted: the grid's bounds; ▲▼: estimates at one)", fontsize=8)
    axes[3].set_title("β MLE per participant (eq. 11-12)", fontsize=9)
    fig.tight_layout()
    return fig


def _people(n: int) -> str:
    return f"{n} participant{'' if n == 1 else 's'}"


def sample_lines(counts: dict) -> list[str]:
    """The report's opening: who was analysed and who was excluded, and why."""
    if not counts:
        return []
    simulated, included = counts["simulated"], counts["include_simulated"]
    lines = [
        "## Participants",
        "",
        f"{_people(counts['participants'])} in the database:",
        "",
        f"- **{_people(counts['analysed'])} analysed**: finished, "
        + (f"{simulated} of them simulated." if included else "none of them simulated."),
        *(
            [f"- {_people(counts['withdrawn'])} withdrawn (their answers kept flagged): excluded."]
            if counts.get("withdrawn")
            else []
        ),
        f"- {_people(counts['unfinished'])} unfinished (no completion time): excluded.",
        f"- {_people(simulated)} simulated (finished): "
        + (
            "included (`--include-simulated`)."
            if included
            else "excluded (`--include-simulated` includes them)."
        ),
    ]
    statuses = counts.get("include_statuses", ("real",))
    for status in ("pilot", "test"):
        if status not in counts:
            continue
        runs = "pilot runs" if status == "pilot" else "tests"
        lines.append(
            f"- {_people(counts[status])} marked {status} (finished; the lab's {runs}): "
            + (
                f"included (`--include-status {status}`)."
                if status in statuses
                else f"excluded (`--include-status {status}` includes them)."
            )
        )
    if counts.get("validation_items"):
        items, close = counts["validation_items"], counts["validation_not_apart"]
        unmeasured = counts.get("validation_unmeasured", 0)
        lines.append(
            f"- Of their {items} answered validation items, {close} showed two trajectories "
            "that do not pass the study's separation criterion (no situation left passed: "
            "the choice and ratings there are close to a guess); they are analysed with the "
            "rest"
            + (f", and {unmeasured} were shown before items were measured." if unmeasured else ".")
        )
    lines.append("")
    if included and simulated:
        lines += [
            "**Simulated and real participants are pooled below**; simulated ratings are a "
            "stand-in, not a model of people.",
            "",
        ]
    return lines


def to_markdown(analysis: StudyAnalysis) -> str:
    """The analysis as a Markdown report: the sample's counts first, then each table."""
    baseline, treatment = analysis.contrast.blocks
    lines = ["# User study analysis", "", *sample_lines(analysis.counts)]
    if analysis.counts and not analysis.counts["analysed"]:
        lines.append("No participant is left to analyse, so there are no results yet.")
        return "\n".join([*lines, ""])
    lines += [
        "## Validation ratings (Table 1): repeated-measures ANOVA, method within subjects",
        "",
        "Ratings are averaged per participant and method before the test (df = 1, n - 1): "
        "the participant is the unit. The paper's test, beside it, counts every rating pair "
        "as a unit (its F(1,175)); a participant's ratings are not independent, so it "
        "overstates the evidence and does not decide.",
        "",
        f"| item | statement | mean {treatment} | mean {baseline} | F | df | p | "
        "the paper's test (every rating pair) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in analysis.likert.to_dict("records"):
        r = SimpleNamespace(**r, mean_treatment=r[f"mean_{treatment}"])
        r.mean_baseline = r.__dict__[f"mean_{baseline}"]
        df = "n/a" if np.isnan(r.F) else f"{r.df_num:.0f}, {r.df_den:.0f}"
        f_value = "n/a" if np.isnan(r.F) else f"{r.F:.2f}"
        p = "n/a" if np.isnan(r.p) else format_p(r.p)
        f_ratings = getattr(r, "F_ratings", np.nan)
        papers = (
            "n/a"
            if np.isnan(f_ratings)
            else f"F(1,{r.df_ratings:.0f}) = {f_ratings:.2f}, p {format_p(r.p_ratings)}"
        )
        lines.append(
            f"| {r.item} | {r.text} | {r.mean_treatment:.2f} | {r.mean_baseline:.2f} | "
            f"{f_value} | {df} | {p} | {papers} |"
        )
    s = analysis.choice_summary
    paper_share = PAPER_SHARE if analysis.contrast == PAPER_CONTRAST else ""
    p = "n/a" if np.isnan(s["sign_test_p"]) else format_p(s["sign_test_p"])
    lines += [
        "",
        "## Validation choices",
        "",
        f"The {treatment} block's trajectory was chosen in {s[f'share_{treatment}']:.0%} of "
        f"{s['situations']} situations{paper_share}. "
        f"{s[f'participants_preferring_{treatment}']} of {s['participants']} participants "
        f"chose it in most of their situations (sign test: p {p}).",
        "",
        "## Post-study questionnaire (the protocol's items; Table 2 first by default)",
        "",
        "| item | statement | mean | sd | n |",
        "|---|---|---|---|---|",
    ]
    for r in analysis.post.itertuples():
        lines.append(f"| {r.item} | {r.text} | {r.mean:.2f} | {r.sd:.2f} | {r.n} |")
    lines += ["", "## β by maximum likelihood (eq. 11-12)", ""]
    if analysis.betas.empty:
        lines.append("No participant has answers in both blocks yet.")
    else:
        b = analysis.betas
        lines += [
            "Reference weights: the MAP of all of a participant's answers. Paper's pilot: "
            f"β_c = {paper.PILOT_BETA_C_COMPARISON:g} (comparison), "
            f"{paper.PILOT_BETA_C_RICH:g} (rich), β_f ≈ 3.8 (its models use "
            f"{paper.NOISY_BETA_F:g}).",
            "",
            f"The grid search runs from {DEFAULT_GRID[0]:g} to {DEFAULT_GRID[-1]:g}: an estimate "
            "on its edge is a bound (≥ or ≤), not a value, and a median is a bound when half "
            "the estimates or more are at one edge. No means: bounded values would bias them.",
            "",
            "| | median | at upper bound | at lower bound | unidentified |",
            "|---|---|---|---|---|",
        ]
        for column in analysis.contrast.beta_estimates():
            flag = b[f"{column}_at_bound"]
            lines.append(
                f"| {column} | {_median_beta(b[column], flag)} | {(flag == UPPER).sum()} | "
                f"{(flag == LOWER).sum()} | {(flag == UNIDENTIFIED).sum()} |"
            )
        feature_block = analysis.contrast.feature_block
        if feature_block is not None:
            answers = b[f"{feature_block}_answers"].sum()
            lines.append(f"\nSkipped feature answers: {b['skips'].sum()} of {answers}.")
        lines += [
            "",
            f"| participant | β_c {baseline} | β_c {treatment} | β_f | skips |",
            "|---|---|---|---|---|",
        ]
        for r in b.to_dict("records"):
            values = " | ".join(
                format_beta(r[c], r[f"{c}_at_bound"]) for c in analysis.contrast.beta_estimates()
            )
            lines.append(f"| {r['participant']} | {values} | {r['skips']} |")
    lines += ["", "![study](study.png)", ""]
    return "\n".join(lines)


def write(analysis: StudyAnalysis, out: str | Path) -> list[Path]:
    """Writes the tables (CSV), ``study_report.md`` and the figure (PNG, PDF) to ``out``.

    ``sample.csv`` says who was analysed and why anyone was excluded.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in ("sample", "likert", "choices", "post", "betas"):
        path = out / f"{name}.csv"
        getattr(analysis, name).to_csv(path, index=False)
        written.append(path)
    pd.DataFrame([analysis.choice_summary]).to_csv(out / "choice_summary.csv", index=False)
    written.append(out / "choice_summary.csv")
    written += save(figure(analysis), out / "study")
    (out / "study_report.md").write_text(to_markdown(analysis))
    written.append(out / "study_report.md")
    return written
