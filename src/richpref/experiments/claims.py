"""The quantitative and directional claims of the paper's Section 5, checked against our runs.

Each claim is a :class:`PaperClaim` record in :data:`CLAIMS`: the preset, arms and measures it
rests on, the direction the paper states, the paper's numbers and, for a claim that does not
reproduce at paper scale, what we found to be the cause and which command and arms show it.
One function, :func:`judge`, turns a record and the statistics into a verdict (yes, partly,
no, not run); :func:`evaluate` does so for every record. No threshold here was tuned to make
a claim pass: directions and significance levels are the paper's.

The judging rules:

* ``higher`` / ``lower`` (two arms a, b): the stats row of (preset, a, b, measure) gives the
  direction (``mean_b`` above / below ``mean_a``; ``final_b`` vs ``final_a`` when judged at
  the final query count) and the mixed model's p: the paper's own test, over (run, query
  count) rows. The per-run model's p (runs as the units: honest about the rows' dependence)
  is shown beside it in the measured text; where the two disagree on significance the text
  says so. Right direction and p < alpha: **yes**;
  right direction only: **partly**; wrong direction (or equal): **no**.
* ``increasing`` (a sweep of arms, in order): each arm's measure averaged over the learning
  curve (per truth first); Spearman rho over the sweep > 0.5 and last > first: **yes**, else
  **no**.
* ``between`` (lower reference, the sweep, upper reference): as ``increasing``, and the
  sweep's ends within 10 % of the references' gap of the lower and upper reference: **yes**;
  the trend without the ends: **partly**; no trend: **no**.
* A claim on several measures: **yes** if every measure says yes, **no** if every one says
  no, else **partly**. **not run** when an arm (or the preset) is missing from the results.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from richpref.authors import (
    AUTHORS_BETA_C_COMPARISON,
    AUTHORS_BETA_C_RICH,
    AUTHORS_BETA_F,
    AUTHORS_ORACLE_BETA,
    AUTHORS_SWEEP_BETA_F_USER,
)
from richpref.experiments.statistics import HIGHER_IS_BETTER, format_p
from richpref.paper import (
    FIG4_BETA_C_COMPARISON,
    FIG4_BETA_C_RICH,
    NOISY_BETA_F,
    PILOT_BETA_C_RICH,
)

DIRECTIONS = ("higher", "lower", "increasing", "between")
"""``higher``/``lower``: arm b's measure above/below arm a's; ``increasing``: rises along the
arms; ``between``: rises along the arms from the first arm's level to the last's."""
POINTS = ("curve average", "final")
"""Where on the learning curve a claim is judged (every claim today: the curve's average)."""
CAUSES = ("method property", "authors' setting", "authors' defect", "our choice", "undetermined")
"""Why a claim does not reproduce at paper scale."""
VERDICTS = ("yes", "partly", "no", "not run")


@dataclass(frozen=True)
class PaperClaim:
    """One claim of the paper (or one control of ours) as data.

    Attributes:
        id: Short stable identifier.
        statement: The claim in words.
        paper: What the paper reports, as text.
        preset: The preset whose results test it.
        arms: ``(a, b)`` for ``higher``/``lower`` (b is the arm the claim is about); the sweep
            in order for ``increasing``; lower reference, sweep, upper reference for
            ``between``.
        measures: The measures judged (see :data:`richpref.paper.MEASURES`).
        direction: One of :data:`DIRECTIONS`.
        alpha: Significance level of a ``higher``/``lower`` claim (the paper's); None for
            trends.
        at: One of :data:`POINTS`.
        paper_values: The paper's numbers as ``(name, value)`` pairs, None if it gives none.
        parameter: The swept parameter's name, for a trend's description.
        cause: One of :data:`CAUSES` for a claim that does not reproduce at paper scale, None
            for one that does.
        shown_by: The command and arms that show the cause (None without a cause).
    """

    id: str
    statement: str
    paper: str
    preset: str
    arms: tuple[str, ...]
    measures: tuple[str, ...]
    direction: str
    alpha: float | None = None
    at: str = "curve average"
    paper_values: tuple[tuple[str, float], ...] | None = None
    parameter: str | None = None
    cause: str | None = None
    shown_by: str | None = None


@dataclass(frozen=True)
class Claim:
    """One claim and its verdict: a row of ``claims.csv``."""

    id: str
    claim: str
    paper: str
    measured: str
    reproduces: str  # "yes", "no", "partly", "not run"
    cause: str = ""
    shown_by: str = ""


_WORDS = {
    "p_truth": "assign higher P(theta_GT)",
    "close_mass": "put more mass near theta_GT",
    "map_alignment": "give a MAP estimate better aligned with theta_GT",
    "regret": "give lower regret",
}
_ORACLE_PAPER = {
    "p_truth": ("F(1,778) = 374.02, p < .0001", 374.02, 1e-4),
    "close_mass": ("F(1,778) = 33.60, p < .0001", 33.60, 1e-4),
    "map_alignment": ("F(1,778) = 4.89, p = .02", 4.89, 0.05),
    "regret": ("F(1,778) = 10.14, p < .01", 10.14, 0.01),
}
_NOISY_PAPER = "F(1,1e+5) > 335, p < .0001 for all four measures"


def _direction(measure: str) -> str:
    return "higher" if HIGHER_IS_BETTER[measure] else "lower"


_ORACLE_REGRET = (
    "richpref simulate oracle --scale paper: arms comparison, rich (20 runs each; see "
    "BENCHMARKS.md for the optimiser change)"
)
_SKIP_RULE = (
    "richpref simulate skip --scale paper: arms no-skip, skip-allowed (a user skips exactly "
    "when every feature probability is within epsilon of uniform, i.e. when the feature "
    "answer would say almost nothing)"
)
_AUTHORS_NOISY = (
    "richpref simulate authors_noisy --scale paper: arm rich-information_gain beats "
    "comparison on every measure in the same domain; the report's asked-query profile"
)

_NOISY_SELECTION = (
    "richpref simulate noisy --scale paper, then richpref analyze: arms comparison-betac=5.65, "
    "rich-random and rich-information_gain beat rich (volume removal); the report's "
    "asked-query profile and regret by feature"
)

_AUTHORS_CLAIMS: tuple[PaperClaim, ...] = (
    *(
        PaperClaim(
            f"authors-oracle-{measure}",
            f"Authors' reading: with oracle answers (model beta = {AUTHORS_ORACLE_BETA:g}), "
            f"rich queries {_WORDS[measure]} than comparison-only queries.",
            paper,
            "authors_oracle",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            alpha,
            paper_values=(("F", value), ("df2", 778.0)),
            # Right direction, weaker than the paper's p: a model beta of 100 is not an
            # oracle (our exact-oracle arms reproduce close mass at p < .0001).
            cause="authors' setting" if measure in ("close_mass", "regret") else None,
            shown_by=(
                "richpref simulate authors_oracle --scale paper against richpref simulate "
                "oracle --scale paper: arms comparison, rich"
            )
            if measure in ("close_mass", "regret")
            else None,
        )
        for measure, (paper, value, alpha) in _ORACLE_PAPER.items()
    ),
    *(
        PaperClaim(
            f"authors-noisy-{measure}",
            f"Authors' reading: with noisy users (comparison-only beta_c = "
            f"{AUTHORS_BETA_C_COMPARISON:g}; rich {AUTHORS_BETA_C_RICH:g}, beta_f = "
            f"{AUTHORS_BETA_F:g}), rich queries {_WORDS[measure]} than comparison-only queries.",
            _NOISY_PAPER,
            "authors_noisy",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            1e-4,
            paper_values=(("F at least", 335.0), ("df2", 1e5)),
            # Rich volume removal asks noise-dominated queries here too.
            cause="method property",
            shown_by=_AUTHORS_NOISY,
        )
        for measure in _WORDS
    ),
    PaperClaim(
        "authors-sweep-interpolates",
        "Authors' reading: as the simulated beta_f rises (beta_c = 100, model beta_f = 2.5), "
        "rich-query performance interpolates between comparison-only and oracle performance.",
        "Fig. 5: monotone improvement from the comparison-only level to the oracle level",
        "authors_beta_sweep",
        (
            "comparison",
            *(f"rich-betaf_s={b:g}" for b in AUTHORS_SWEEP_BETA_F_USER),
            "rich-oracle",
        ),
        ("close_mass", "p_truth"),
        "between",
        parameter="beta_f_s",
        # With near-noise-free comparisons (beta_c = 100) every rich arm stays below
        # comparison-only: the learner's beta_f = 2.5 feature model and volume removal's
        # query choice cost more than the feature answers bring.
        cause="method property",
        shown_by=(
            "richpref simulate authors_beta_sweep --scale paper: arms comparison, "
            "rich-betaf_s=40, rich-oracle"
        ),
    ),
    PaperClaim(
        "authors-skip-helps",
        "Authors' reading: allowing users to say 'I don't know' helps (more mass near theta_GT).",
        "close-theta mass 0.8 vs 0.6 after 40 queries (one truth)",
        "authors_skip",
        ("no-skip", "skip-allowed"),
        ("close_mass",),
        "higher",
        0.05,
        paper_values=(("close_mass no-skip", 0.6), ("close_mass skip-allowed", 0.8)),
    ),
    PaperClaim(
        "authors-skip-modeling-hurts",
        "Authors' reading: modelling skips with the authors' code's objective hurts compared "
        "with allowing but not modelling them.",
        "close-theta mass 0.23 vs 0.9 (one truth)",
        "authors_skip",
        ("skip-allowed", "skip-modeled"),
        ("close_mass",),
        "lower",
        0.05,
        paper_values=(("close_mass skip-allowed", 0.9), ("close_mass skip-modeled", 0.23)),
        # Their user never skips and their objective does not follow eq. 9-10, yet modelling
        # skips helps here as it does with ours: neither explains the paper's result.
        cause="undetermined",
        shown_by=(
            "richpref simulate authors_skip --scale paper: arms skip-allowed, skip-modeled, "
            "skip-modeled-eq10 (skip rates in the report)"
        ),
    ),
)
"""The same claims under the authors' code's reading (domain, betas, user and objective)."""

CLAIMS: tuple[PaperClaim, ...] = (
    *(
        PaperClaim(
            f"oracle-{measure}",
            f"With oracle users, rich queries {_WORDS[measure]} than comparison-only queries.",
            paper,
            "oracle",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            alpha,
            paper_values=(("F", value), ("df2", 778.0)),
            # With the converged optimiser the regret gap (0.129 vs 0.105 averaged over the
            # curve) is within noise for 20 runs; with the old 20-iteration optimiser it was
            # significant, partly from the optimiser's own gaps.
            cause="undetermined" if measure == "regret" else None,
            shown_by=_ORACLE_REGRET if measure == "regret" else None,
        )
        for measure, (paper, value, alpha) in _ORACLE_PAPER.items()
    ),
    *(
        PaperClaim(
            f"noisy-{measure}",
            f"With noisy users, rich queries {_WORDS[measure]} than comparison-only queries.",
            _NOISY_PAPER,
            "noisy",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            1e-4,
            paper_values=(("F at least", 335.0), ("df2", 1e5)),
            # Rich volume removal asks queries where the user's feature noise spreads the
            # answers, rarely speed, and gets the speed weight's sign wrong.
            cause="method property" if measure == "regret" else None,
            shown_by=_NOISY_SELECTION if measure == "regret" else None,
        )
        for measure in _WORDS
    ),
    *(
        PaperClaim(
            f"noisy-control-{measure}",
            f"Control (not in the paper): rich queries {_WORDS[measure]} than comparison-only "
            f"queries answered with the rich block's beta_c = {PILOT_BETA_C_RICH:g}, i.e. the "
            "feature answers help beyond the pilot's more accurate rich-block comparisons.",
            "not tested in the paper",
            "noisy",
            ("comparison-betac=5.65", "rich"),
            (measure,),
            _direction(measure),
            1e-4,
            cause="method property",
            shown_by=_NOISY_SELECTION,
        )
        for measure in ("p_truth", "close_mass")
    ),
    PaperClaim(
        "fig4-converges-faster",
        "With Fig. 4's noise as the authors' code sets it (comparison-only beta_c = "
        f"{AUTHORS_BETA_C_COMPARISON:g}; rich beta_c = {AUTHORS_BETA_C_RICH:g}, beta_f = "
        f"{AUTHORS_BETA_F:g}), rich queries concentrate the belief near theta_GT faster than "
        "comparison-only queries.",
        "Fig. 4 scatter (qualitative)",
        "noisy_fig4",
        ("comparison", "rich"),
        ("close_mass",),
        "higher",
        0.05,
    ),
    PaperClaim(
        "fig4-caption-converges-faster",
        "The same with Fig. 4's caption read literally (comparison-only beta_c = "
        f"{FIG4_BETA_C_COMPARISON:g}, rich beta_c = {FIG4_BETA_C_RICH:g}).",
        "Fig. 4 scatter (qualitative)",
        "noisy_fig4_caption",
        ("comparison", "rich"),
        ("close_mass",),
        "higher",
        0.05,
        # The caption's superscripts are swapped relative to the text's pilot values
        # (1.6 and 5.65) and the authors' code (2 and 5).
        cause="authors' setting",
        shown_by=(
            "richpref simulate noisy_fig4_caption --scale paper (caption: comparison beta_c = "
            f"{FIG4_BETA_C_COMPARISON:g}, rich {FIG4_BETA_C_RICH:g}) against richpref simulate "
            f"noisy_fig4 --scale paper (code: {AUTHORS_BETA_C_COMPARISON:g}, "
            f"{AUTHORS_BETA_C_RICH:g}): arms comparison, rich"
        ),
    ),
    PaperClaim(
        "sweep-interpolates",
        "As the simulated beta_f goes from 0 to inf, rich-query performance interpolates between "
        "comparison-only and oracle performance.",
        "Fig. 5: monotone improvement from the comparison-only level to the oracle level",
        "beta_sweep",
        (
            "comparison",
            *(f"rich-betaf_s={b}" for b in ("0", "0.5", "1", "2.5", "5", "10", "inf")),
            "rich-oracle",
        ),
        ("close_mass", "p_truth"),
        "between",
        parameter="beta_f_s",
        # A learner that models feature answers with beta_f_m = 2.5 discounts perfect ones:
        # the sweep rises from the comparison-only level but stops short of the oracle model.
        cause="method property",
        shown_by=(
            "richpref simulate beta_sweep --scale paper: arm rich-betaf_s=inf (model beta_f = "
            f"{NOISY_BETA_F:g}) against rich-oracle (model beta_f = inf)"
        ),
    ),
    PaperClaim(
        "skip-helps",
        "Allowing users to say 'I don't know' helps: more mass near theta_GT than answering "
        "every feature query.",
        "close-theta mass 0.8 vs 0.6; P(theta_GT) 0.016 vs 0.012 after 40 queries (one truth)",
        "skip",
        ("no-skip", "skip-allowed"),
        ("close_mass",),
        "higher",
        0.05,
        paper_values=(("close_mass no-skip", 0.6), ("close_mass skip-allowed", 0.8)),
        cause="method property",
        shown_by=_SKIP_RULE,
    ),
    PaperClaim(
        "skip-allowed-p-truth",
        "Allowing skips raises P(theta_GT).",
        "0.012 -> 0.016 after 40 queries (one truth)",
        "skip",
        ("no-skip", "skip-allowed"),
        ("p_truth",),
        "higher",
        0.05,
        paper_values=(("p_truth no-skip", 0.012), ("p_truth skip-allowed", 0.016)),
        cause="method property",
        shown_by=_SKIP_RULE,
    ),
    PaperClaim(
        "skip-modeling-hurts",
        "Modelling skips in the learner (skip-aware objective, eq. 10) hurts compared with "
        "allowing but not modelling them.",
        "close-theta mass 0.23 vs 0.9; P(theta_GT) 0.003 vs 0.016 (one truth)",
        "skip",
        ("skip-allowed", "skip-modeled"),
        ("close_mass",),
        "lower",
        0.05,
        paper_values=(
            ("close_mass skip-allowed", 0.9),
            ("close_mass skip-modeled", 0.23),
            ("p_truth skip-allowed", 0.016),
            ("p_truth skip-modeled", 0.003),
        ),
        # The skip-aware objective picks queries users answer (1 % skipped); why the paper's
        # learner lost so much is not settled.
        cause="undetermined",
        shown_by="richpref simulate skip --scale paper: arms skip-allowed, skip-modeled",
    ),
    *_AUTHORS_CLAIMS,
)
"""Every claim :func:`evaluate` checks, in report order."""


def _row(stats: pd.DataFrame, preset: str, a: str, b: str, measure: str):
    if stats.empty:
        return None
    rows = stats[
        (stats.preset == preset)
        & (stats.arm_a == a)
        & (stats.arm_b == b)
        & (stats.measure == measure)
    ]
    return None if rows.empty else rows.iloc[0]


def curve_means(results: pd.DataFrame) -> pd.DataFrame:
    """Per preset, arm and measure: the measure averaged over all query counts (truth first).

    With oracle comparisons every arm may reach the truth before the last query, so the final
    value alone cannot show an interpolation; the height of the learning curve can.

    Returns:
        Columns ``preset``, ``arm``, ``measure``, ``value``.
    """
    columns = ["preset", "arm", "measure", "value"]
    measures = [m for m in HIGHER_IS_BETTER if m in results.columns]
    if results.empty or not measures:
        return pd.DataFrame(columns=columns)
    per_truth = results.groupby(["preset", "arm", "truth"])[measures].mean()
    means = per_truth.groupby(["preset", "arm"]).mean()
    return means.reset_index().melt(["preset", "arm"], var_name="measure", value_name="value")[
        columns
    ]


def _combine(verdicts: list[str]) -> str:
    if "not run" in verdicts:
        return "not run"
    if set(verdicts) == {"yes"}:
        return "yes"
    return "no" if set(verdicts) == {"no"} else "partly"


def _pairwise(claim: PaperClaim, stats: pd.DataFrame, measure: str) -> tuple[str, str]:
    a, b = claim.arms
    row = _row(stats, claim.preset, a, b, measure)
    if row is None:
        return "not run", ""
    measured = (
        f"mean {a} {row.mean_a:.4g} vs {b} {row.mean_b:.4g} (after the last query "
        f"{row.final_a:.4g} vs {row.final_b:.4g}); mixed model F(1,{row.df2}) = {row.F:.2f}, "
        f"p {format_p(row.p)}"
    )
    value_a, value_b = (
        (row.final_a, row.final_b) if claim.at == "final" else (row.mean_a, row.mean_b)
    )
    right = value_b > value_a if claim.direction == "higher" else value_b < value_a
    significant = bool(np.isfinite(row.p) and row.p < claim.alpha)
    f_runs = getattr(row, "F_runs", np.nan)
    if np.isfinite(f_runs):
        measured += f"; per run F(1,{row.df_runs}) = {f_runs:.2f}, p {format_p(row.p_runs)}"
        if right and significant != bool(row.p_runs < claim.alpha):
            only = "rows" if significant else "per-run"
            measured += f" (significant at {claim.alpha:g} under the {only} model only)"
    return ("yes" if right and significant else ("partly" if right else "no")), measured


def _trend(claim: PaperClaim, curves: pd.DataFrame, measure: str) -> tuple[str, str]:
    data = curves[(curves.preset == claim.preset) & (curves.measure == measure)]
    means = data.set_index("arm")["value"]
    if any(arm not in means.index for arm in claim.arms):
        return "not run", ""
    refs = claim.direction == "between"
    sweep = list(claim.arms[1:-1] if refs else claim.arms)
    values = np.array([means[arm] for arm in sweep], dtype=float)
    rho = spearmanr(np.arange(len(values)), values).statistic if np.ptp(values) > 0 else np.nan
    low, high = values[0], values[-1]
    trend = bool(np.isfinite(rho) and rho > 0.5 and high > low)
    first = sweep[0].rsplit("=", 1)[-1]
    last = sweep[-1].rsplit("=", 1)[-1]
    parameter = claim.parameter or "the sweep"
    if not refs:
        measured = (
            f"{measure} averaged over the learning curve: {parameter}={first} {low:.3g} … "
            f"{last} {high:.3g}; Spearman rho over {parameter} {rho:.2f}"
        )
        return ("yes" if trend else "no"), measured
    lower, upper = means[claim.arms[0]], means[claim.arms[-1]]
    # Each end within 10 % of the references' gap of its reference.
    tol = 0.1 * abs(upper - lower)
    ends = abs(low - lower) <= tol and high >= upper - tol
    measured = (
        f"{measure} averaged over the learning curve: {claim.arms[0].removeprefix('rich-')} "
        f"{lower:.3g}, {parameter}={first} {low:.3g} … {last} {high:.3g}, "
        f"{claim.arms[-1].removeprefix('rich-')} {upper:.3g}; Spearman rho over {parameter} "
        f"{rho:.2f}"
    )
    return ("yes" if trend and ends else ("partly" if trend else "no")), measured


def judge(claim: PaperClaim, stats: pd.DataFrame, curves: pd.DataFrame) -> Claim:
    """The verdict on one claim (the rules are in the module docstring).

    Args:
        claim: The record.
        stats: :func:`richpref.experiments.statistics.analyze`'s table.
        curves: :func:`curve_means` of the results (used by trend claims only).

    Returns:
        The claim's row of ``claims.csv``; ``cause`` and ``shown_by`` are filled in only when
        the verdict is ``no`` or ``partly``.
    """
    pairwise = claim.direction in ("higher", "lower")
    judged = [
        _pairwise(claim, stats, m) if pairwise else _trend(claim, curves, m) for m in claim.measures
    ]
    verdict = _combine([v for v, _ in judged])
    if verdict == "not run":
        present = set(stats.preset) if not stats.empty else set()
        present |= set(curves.preset) if not curves.empty else set()
        measured = (
            f"preset {claim.preset!r} not run"
            if claim.preset not in present
            else f"arm(s) of {', '.join(claim.arms)} in preset {claim.preset!r} not run"
        )
    else:
        measured = "; ".join(m for _, m in judged)
    failing = verdict in ("no", "partly")
    return Claim(
        claim.id,
        claim.statement,
        claim.paper,
        measured,
        verdict,
        (claim.cause or "") if failing else "",
        (claim.shown_by or "") if failing else "",
    )


def evaluate(stats: pd.DataFrame, results: pd.DataFrame) -> pd.DataFrame:
    """Every claim's verdict, one row each."""
    curves = curve_means(results)
    return pd.DataFrame([asdict(judge(claim, stats, curves)) for claim in CLAIMS])


def to_markdown(claims: pd.DataFrame) -> str:
    """A Markdown table of :func:`evaluate`'s output."""
    lines = [
        "| claim | paper | measured | reproduces | cause | shown by |",
        "|---|---|---|---|---|---|",
    ]
    for row in claims.itertuples():
        lines.append(
            f"| {row.claim} | {row.paper} | {row.measured} | **{row.reproduces}** | "
            f"{_cell(row.cause)} | {_cell(row.shown_by)} |"
        )
    return "\n".join(lines) + "\n"


def _cell(value) -> str:
    return "" if not isinstance(value, str) else value
