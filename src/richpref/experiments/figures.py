"""Figures matching the paper's (matplotlib, written as PNG and PDF).

* :func:`measures_figure`: the four measures against the number of queries, mean with a
  standard-error band over ground truths (the oracle, noisy and skip figures).
* :func:`scatter_figure`: every hypothesis' final probability against its dot product with the
  truth (the noisy and skip scatter figures).
* :func:`sweep_figure`: the four measures, averaged over the learning curve, across the
  simulated beta_f.

Every arm keeps one colour and line style in every figure (:func:`arm_style`): the paper's
arms have fixed ones, any other arm gets one from a hash of its name, always from the
Okabe-Ito palette, which stays distinguishable with the common colour-vision deficiencies.
More than :data:`MAX_ARMS_PER_PANEL` arms are drawn as small multiples: one row of panels per
group of arms, each row with the comparison-only baseline repeated for reference.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from richpref.paper import MEASURES, NOISY_BETA_F

TITLES = {
    "p_truth": r"$P(\theta_{GT})$",
    "close_mass": r"mass with $\theta\cdot\theta_{GT}>0.9$",
    "map_alignment": r"$\theta_{GT}\cdot\hat\theta$",
    "regret": "regret",
}


OKABE_ITO = {
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "bluish green": "#009E73",
    "reddish purple": "#CC79A7",
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "black": "#000000",
}
"""The Okabe-Ito palette (its yellow left out: too pale on white)."""

FIXED_STYLES = {
    "comparison": ("blue", "-"),
    "rich": ("vermillion", "-"),
    "rich-oracle": ("black", ":"),
    "no-skip": ("blue", "-"),
    "skip-allowed": ("vermillion", "-"),
}
"""The paper's arms' colours and line styles, the same in every figure."""

LINE_STYLES = ("-", "--", "-.", ":")
MAX_ARMS_PER_PANEL = 5
"""More arms than this in one figure are drawn as small multiples."""


def arm_style(arm: str) -> dict:
    """The colour and line style of ``arm`` in every figure: ``{"color": ..., "ls": ...}``.

    A paper arm's fixed style (:data:`FIXED_STYLES`); any other's from a hash of its name, so
    the same arm looks the same in every figure and every run.
    """
    if arm in FIXED_STYLES:
        name, style = FIXED_STYLES[arm]
        return {"color": OKABE_ITO[name], "ls": style}
    colours = list(OKABE_ITO.values())
    digest = int(hashlib.sha256(arm.encode()).hexdigest()[:8], 16)
    return {
        "color": colours[digest % len(colours)],
        "ls": LINE_STYLES[(digest // len(colours)) % len(LINE_STYLES)],
    }


def arm_groups(arms: list[str], baseline: str = "comparison") -> list[list[str]]:
    """``arms`` in rows of at most :data:`MAX_ARMS_PER_PANEL`, each with ``baseline`` first.

    One row when they fit in one panel; else groups of ``MAX_ARMS_PER_PANEL - 1`` arms, the
    baseline (when it is one of them) repeated at the head of every row for reference.
    """
    if len(arms) <= MAX_ARMS_PER_PANEL:
        return [list(arms)]
    head = [baseline] if baseline in arms else []
    rest = [a for a in arms if a != baseline]
    size = MAX_ARMS_PER_PANEL - len(head)
    return [head + rest[k : k + size] for k in range(0, len(rest), size)]


def save(fig: Figure, path: str | Path) -> list[Path]:
    """Writes ``fig`` as ``path`` with ``.png`` and ``.pdf``; returns both paths.

    Cropped to the drawn content as ``bbox_inches="tight"`` would, with the box measured
    once: "tight" draws the figure once more for each file to measure it, which made saving
    two and a half times slower.
    """
    import matplotlib

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig.set_dpi(DPI)
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    box = fig.get_tightbbox(canvas.get_renderer())
    box = box.padded(matplotlib.rcParams["savefig.pad_inches"])
    out = []
    for suffix in (".png", ".pdf"):
        target = path.with_suffix(suffix)
        fig.savefig(target, dpi=DPI, bbox_inches=box)
        out.append(target)
    return out


DPI = 130
"""The figures' resolution in PNG (dots per inch)."""


def _per_truth(table: pd.DataFrame, measure: str) -> pd.DataFrame:
    """Mean over seeds per (arm, truth, step), then mean and SE over truths per (arm, step)."""
    from richpref.experiments.statistics import with_truth_units

    table = with_truth_units(table)
    per_truth = table.groupby(["arm", "truth", "step"])[measure].mean().reset_index()
    stats = per_truth.groupby(["arm", "step"])[measure].agg(["mean", "std", "count"])
    stats["se"] = stats["std"].fillna(0.0) / np.sqrt(stats["count"])
    return stats.reset_index()


def measures_figure(table: pd.DataFrame, arms: list[str] | None = None, title: str = "") -> Figure:
    """Four panels, one per measure: mean over ground truths ± one standard error.

    With more than :data:`MAX_ARMS_PER_PANEL` arms, one row of four panels per group of arms
    (:func:`arm_groups`), the rows sharing each measure's axis.
    """
    arms = arms or sorted(table["arm"].unique())
    groups = arm_groups(arms)
    fig = Figure(figsize=(14, 3.4 * len(groups)))
    grid = np.atleast_2d(fig.subplots(len(groups), 4, sharey="col" if len(groups) > 1 else False))
    stats_of = {m: _per_truth(table[table["arm"].isin(arms)], m) for m in MEASURES}
    for row, group in zip(grid, groups, strict=True):
        for ax, measure in zip(row, MEASURES, strict=True):
            _measure_panel(ax, table, stats_of[measure], group, measure)
        measured = [i for i, m in enumerate(MEASURES) if table[m].notna().any()]
        row[measured[0] if measured else 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def _measure_panel(ax, table: pd.DataFrame, stats: pd.DataFrame, arms: list[str], measure) -> None:
    """One measure's learning curves of ``arms`` on ``ax``."""
    for arm in arms:
        rows = stats[stats["arm"] == arm]
        style = arm_style(arm)
        ax.plot(rows["step"], rows["mean"], label=arm, lw=1.6, **style)
        ax.fill_between(
            rows["step"],
            rows["mean"] - rows["se"],
            rows["mean"] + rows["se"],
            alpha=0.15,
            color=style["color"],
        )
    # Truths off the grid have no P(theta_GT); particle beliefs no regret.
    missing = [a for a in arms if table.loc[table["arm"] == a, measure].isna().all()]
    if missing:
        text = "not measured: " + ", ".join(missing)
        if len(missing) == len(arms):
            text = "not measured (truths off the grid)" if measure == "p_truth" else text
        every = len(missing) == len(arms)  # centred; else along the top, above the data
        ax.text(
            0.5,
            0.5 if every else 0.97,
            text,
            transform=ax.transAxes,
            ha="center",
            va="center" if every else "top",
            fontsize=7,
            color="grey",
        )
    ax.set_title(TITLES[measure])
    ax.set_xlabel("number of queries")
    ax.grid(alpha=0.3)


def scatter_figure(beliefs: pd.DataFrame, arms: list[str], truth: int | None = None) -> Figure:
    """Final probability of every hypothesis against its dot product with the ground truth."""
    truth = int(beliefs["truth"].min()) if truth is None else truth
    fig = Figure(figsize=(4.2 * len(arms), 3.6))
    axes = np.atleast_1d(fig.subplots(1, len(arms), sharey=True))
    for ax, arm in zip(axes, arms, strict=True):
        rows = beliefs[(beliefs["arm"] == arm) & (beliefs["truth"] == truth)]
        ax.scatter(
            rows["dot_truth"], rows["probability"], s=6, alpha=0.6, color=arm_style(arm)["color"]
        )
        ax.set_title(f"{arm} (truth {truth})")
        ax.set_xlabel(r"$\theta\cdot\theta_{GT}$")
        ax.set_yscale("symlog", linthresh=1e-4)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(r"$P(\theta)$ after the last query")
    fig.tight_layout()
    return fig


def _beta_of(arm: str) -> float:
    return float(arm.split("=", 1)[1])


def sweep_figure(table: pd.DataFrame) -> Figure:
    """The four measures across the simulated beta_f (beta_sweep), averaged over all queries.

    The sweep claim is judged on the height of the learning curve: with oracle comparisons
    every arm may reach the truth before the last query.
    """
    final = table
    sweep_arms = sorted(
        (a for a in final["arm"].unique() if a.startswith("rich-betaf_s=")), key=_beta_of
    )
    betas = [_beta_of(a) for a in sweep_arms]
    finite = [b for b in betas if math.isfinite(b)]
    inf_at = (max(finite) * 2) if finite else 1.0
    xs = [b if math.isfinite(b) else inf_at for b in betas]
    fig = Figure(figsize=(14, 3.4))
    axes = fig.subplots(1, 4)
    for ax, measure in zip(axes, MEASURES, strict=True):
        per_truth = final.groupby(["arm", "truth"])[measure].mean()  # the curve's height
        stats = per_truth.groupby("arm").agg(["mean", "std", "count"])
        stats["se"] = stats["std"].fillna(0.0) / np.sqrt(stats["count"])
        means = [stats.loc[a, "mean"] for a in sweep_arms]
        ses = [stats.loc[a, "se"] for a in sweep_arms]
        ax.errorbar(
            xs,
            means,
            yerr=ses,
            marker="o",
            color=arm_style("rich")["color"],
            label=rf"rich, $\beta^f_m={NOISY_BETA_F:g}$",
        )
        for ref, style in (("comparison", "--"), ("rich-oracle", ":")):
            if ref in stats.index:
                ax.axhline(stats.loc[ref, "mean"], ls=style, color="grey", label=ref)
        ax.set_xscale("symlog", linthresh=0.5)
        ax.set_xticks(xs)
        ax.set_xticklabels([f"{b:g}" if math.isfinite(b) else "∞" for b in betas], fontsize=7)
        ax.set_xlabel(r"simulated $\beta^f_s$")
        ax.set_title(f"{TITLES[measure]}, mean over queries")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def synthesis_figure(table: pd.DataFrame) -> Figure:
    """Synthesising arms per step: the objective over the best pool query's, wins, seconds.

    Three panels, each a mean over runs: the relative gain ``objective / pool_objective - 1``
    (never below 0: synthesis starts from the pool), the share of steps whose asked query was
    synthesised (the rest asked the best pool query), and the seconds per query.
    """
    rows = table[table["step"] > 0].dropna(subset=["objective"])
    fig = Figure(figsize=(11, 3.2))
    axes = fig.subplots(1, 3)
    pool = rows["pool_objective"].abs().where(rows["pool_objective"].abs() > 0)
    rows = rows.assign(gain=rows["objective"] / pool - 1.0)
    panels = (
        ("gain", "objective / best pool query's - 1"),
        ("synthesised", "share of steps asking a synthesised query"),
        ("synthesis_seconds", "seconds per query"),
    )
    for ax, (column, title) in zip(axes, panels, strict=True):
        for arm, group in rows.groupby("arm", sort=True):
            mean = group.groupby("step")[column].mean()
            ax.plot(mean.index, mean.to_numpy(), label=str(arm), lw=1.6, **arm_style(str(arm)))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("number of queries")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def preset_figures(
    preset: str, table: pd.DataFrame, beliefs: pd.DataFrame, out: str | Path
) -> list[Path]:
    """All figures of one preset's results, written under ``out``; returns the PNG paths."""
    out = Path(out)
    written = []
    arms = sorted(table["arm"].unique())
    extras = ("-information_gain", "-random", "-disagreement")
    main = [a for a in arms if not any(extra in a for extra in extras)]
    if preset.endswith("beta_sweep"):
        written.append(save(sweep_figure(table), out / f"{preset}_sweep")[0])
        main = [a for a in main if not a.startswith("rich-betaf_s=")] + [
            a for a in arms if a in ("rich-betaf_s=0", "rich-betaf_s=2.5", "rich-betaf_s=0.01")
        ]
    written.append(save(measures_figure(table, main, preset), out / f"{preset}_measures")[0])
    if len(main) != len(arms):
        written.append(save(measures_figure(table, arms, preset), out / f"{preset}_all_arms")[0])
    if "objective" in table and table["objective"].notna().any():
        written.append(save(synthesis_figure(table), out / f"{preset}_synthesis")[0])
    scattered = ("oracle", "noisy", "noisy_fig4", "noisy_fig4_caption", "skip")
    if not beliefs.empty and preset.removeprefix("authors_") in scattered:
        scatter_arms = [a for a in main if a in set(beliefs["arm"])]
        written.append(save(scatter_figure(beliefs, scatter_arms), out / f"{preset}_scatter")[0])
    return written
