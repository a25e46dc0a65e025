"""The quantitative and directional claims of the paper's Section 5, checked against our runs.

Each claim is a :class:`PaperClaim` record in :data:`CLAIMS`: the preset, arms and measures it
rests on, the direction the paper states, the paper's numbers and, for a claim that does not
reproduce at paper scale, what we found to be the cause and which command and arms show it.
The records live in :mod:`richpref.experiments.claim_records` (re-exported here).
One function, :func:`judge`, turns a record and the statistics into a verdict (yes, partly,
no, not run); :func:`evaluate` does so for every record. No threshold here was tuned to make
a claim pass: directions and significance levels are the paper's.

The judging rules:

* ``higher`` / ``lower`` (two arms a, b): the **judge** is the truth-level test
  (:func:`richpref.experiments.statistics.truth_test`): each ground truth is one unit, its
  arms' means over seeds and the learning curve (or the last query, ``at="final"``) a
  paired observation; with several domain draws, each domain is the unit. Its direction
  (the mean difference over units) and its p against the claim's ``alpha`` decide: right
  direction and p < alpha: **yes**; right direction only: **partly**; wrong direction (or
  equal): **no**. The paper's own test (the mixed model over (run, query count) rows) and
  the per-run model are shown beside it, labelled as such; they never decide.
* ``equivalent`` (two arms a, b; the paper's "does not decrease significantly", "is
  comparable with"): two one-sided tests at the truth level (TOST). The margin is a declared
  fraction (``margin_fraction``: a tenth, the tolerance ``between`` gives a sweep's ends) of a
  reference range in the same preset, the truth-level mean difference of ``margin_arms``
  (comparison-only to oracle rich queries for the beta_f sweep; comparison-only to rich
  queries users answer in full for the skip claim); the 90 %
  interval of b - a (alpha = .05 each side) inside (-margin, +margin): **yes**; the estimate
  inside but not its interval: **partly** (insufficient evidence); the estimate at or past
  the margin: **no**. A non-significant difference is never read as equivalence.
* ``increasing`` (a sweep of arms, in order): each arm's measure averaged over the learning
  curve (per truth first); Spearman rho over the sweep > 0.5 and last > first: **yes**, else
  **no**.
* ``between`` (lower reference, the sweep, upper reference): as ``increasing``, and the
  sweep's ends within 10 % of the references' gap of the lower and upper reference: **yes**;
  the trend without the ends: **partly**; no trend: **no**.
* A claim on several measures: **yes** if every measure says yes, **no** if every one says
  no, else **partly**. **not run** when an arm (or the preset) is missing from the results.
* **not testable** when the two arms cannot differ: they asked the same queries and got the
  same answers in every run, or the claim is about skipping (``needs_skips``) and the arm
  that allows it skipped no answer.

Every verdict but **yes** carries a cause: the record's (what was found at paper scale), else
``insufficient evidence`` for a right direction below significance, ``not testable`` for
arms that cannot differ, and ``undetermined`` otherwise. Each row also says whether it holds
at .05, beside its own alpha.

One piece above 500 lines: the rules above are the cases of one function (:func:`judge`) and
read together; the records are apart (:mod:`~richpref.experiments.claim_records`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from richpref.experiments import statistics
from richpref.experiments.claim_records import (  # noqa: F401 (re-exported: the records' API)
    ALPHA_CONVENTIONAL,
    CAUSES,
    CLAIMS,
    DIRECTIONS,
    POINTS,
    Direction,
    PaperClaim,
)
from richpref.experiments.statistics import HIGHER_IS_BETTER, format_p

JUDGED_CAUSES = (*CAUSES, "insufficient evidence", "not testable")
"""Every cause a verdict may carry: a record's, or one the judge finds itself."""
VERDICTS = ("yes", "partly", "no", "not run", "not testable")


@dataclass(frozen=True)
class Claim:
    """One claim and its verdict: a row of ``claims.csv``.

    Attributes:
        id: The record's identifier.
        claim: The statement.
        paper: What the paper reports.
        measured: The judge's test, then the paper's test and the per-run model, as text.
        reproduces: One of :data:`VERDICTS`.
        cause: One of :data:`JUDGED_CAUSES` for any verdict but ``yes``; empty for ``yes``.
        shown_by: What shows the cause.
        alpha: The level the judge used (NaN for trend claims).
        alpha_source: Where that level comes from.
        holds_at_05: ``yes``/``no``: the same judge at .05 (``n/a`` for trends and
            claims not run or not testable).
        units: Independent units of the judge's test (truths, or domains), 0 for trends.
        p: The judge's p-value (NaN for trends).
        paper_test_p: The paper's own test's p-value (the mixed model over rows), NaN if none.
        across_domains: For a claim on several domain draws: ``holds across domains`` (the
            judge over domains says yes), ``holds on some domains (d1, d3)`` (their own
            truth-level tests say yes at alpha, the judge over domains does not), or ``no
            effect shown``; empty for a claim on one domain.
        per_domain: Each draw's truth-level verdict, effect and p, and the effects' spread.
    """

    id: str
    claim: str
    paper: str
    measured: str
    reproduces: str
    cause: str = ""
    shown_by: str = ""
    alpha: float = float("nan")
    alpha_source: str = ""
    holds_at_05: str = "n/a"
    units: int = 0
    p: float = float("nan")
    paper_test_p: float = float("nan")
    across_domains: str = ""
    per_domain: str = ""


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
    results = pd.concat(
        [statistics.with_truth_units(r) for _, r in results.groupby("preset", sort=True)]
    )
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


def _paper_test_text(row) -> str:
    """The paper's test (and the per-run model) of a stats row, labelled as not the judge."""
    if not np.isfinite(getattr(row, "F", math.nan)):  # one ground truth: nothing to fit
        return "the paper's test (mixed model over rows): n/a (needs two ground truths)"
    text = (
        f"the paper's test (mixed model over rows): F(1,{row.df2}) = {row.F:.2f}, "
        f"p {format_p(row.p)}"
    )
    f_runs = getattr(row, "F_runs", np.nan)
    if np.isfinite(f_runs):
        text += f"; per-run model F(1,{row.df_runs}) = {f_runs:.2f}, p {format_p(row.p_runs)}"
    return text


def _judge_test(row, at: str) -> tuple[float, float, float]:
    """``(effect, F, p)`` of the judge's test in a stats row (NaN where the row has none)."""
    suffix = "_final" if at == "final" else ""
    return tuple(
        float(getattr(row, f"{name}{suffix}", np.nan))
        for name in ("effect_units", "F_units", "p_units")
    )


def _count(row, name: str, default: int = 0) -> int:
    """An integer field of a stats row; ``default`` where the row has none (or NaN)."""
    value = getattr(row, name, default)
    try:
        return int(value) if np.isfinite(float(value)) else default
    except (TypeError, ValueError):
        return default


def _untestable(claim: PaperClaim, row) -> str:
    """Why the claim's two arms cannot differ in this row's results, or ``""``."""
    a, b = claim.arms
    if _count(row, "identical_streams") == 1:
        return f"arms {a} and {b} asked the same queries and got the same answers in every run"
    answers = _count(row, "answers_b")
    if claim.needs_skips and answers and _count(row, "skips_b") == 0:
        return (
            f"arm {b}'s users skipped no feature answer (0 of {answers}): the arms differ only "
            "in a skip that never happened, so they are the same process"
        )
    return ""


def _pairwise(claim: PaperClaim, stats: pd.DataFrame, measure: str) -> tuple[str, str, dict]:
    a, b = claim.arms
    row = _row(stats, claim.preset, a, b, measure)
    if row is None:
        return "not run", "", {}
    value_a, value_b = (
        (row.final_a, row.final_b) if claim.at == "final" else (row.mean_a, row.mean_b)
    )
    means = (
        f"mean {a} {row.mean_a:.4g} vs {b} {row.mean_b:.4g} (after the last query "
        f"{row.final_a:.4g} vs {row.final_b:.4g})"
    )
    paper_test = _paper_test_text(row)
    facts = {"paper_test_p": float(row.p)}
    untestable = _untestable(claim, row)
    if untestable:
        return "not testable", f"{means}; not testable: {untestable}; {paper_test}", facts
    effect, f_value, p = _judge_test(row, claim.at)
    units = _count(row, "units")
    if not np.isfinite(effect):  # statistics without the truth-level columns
        effect = value_b - value_a
    higher = claim.direction == "higher"
    right = effect > 0 if higher else effect < 0
    better = _count(row, "wins_units" if higher else "below_units", -1)
    kind = getattr(row, "unit", "truth")
    unit = statistics.UNIT_PLURALS.get(kind, "truths")
    level = {"domain": f"over {units} domains", "run": f"over {units} runs of one truth"}
    judge = f"judge ({level.get(kind, 'truth level')}): {b} - {a} = {effect:.4g}"
    if np.isfinite(p):  # F is inf where every unit moved by the same amount
        judge += f", F(1,{units - 1}) = {f_value:.2f}, p {format_p(p)}"
        if better >= 0:  # -1: unknown (an old stats.md)
            judge += f", the claimed way on {better}/{units} {unit}"
        mde = float(getattr(row, "mde_units", np.nan))
        if np.isfinite(mde) and claim.at != "final":
            judge += f"; detectable at .05 with 80 % power: abs(effect) >= {mde:.3g}"
    else:
        judge += ", no test (no spread between units, or fewer than two)"
    significant = bool(np.isfinite(p) and p < claim.alpha)
    at_05 = bool(np.isfinite(p) and p < ALPHA_CONVENTIONAL)
    facts.update(
        p=p,
        units=units,
        holds_at_05="yes" if right and at_05 else "no",
        better=better,
    )
    verdict = "yes" if right and significant else ("partly" if right else "no")
    return verdict, f"{means}; {judge}; {paper_test}", facts


def equivalence_interval(effect: float, f_value: float, units: int, alpha: float) -> tuple:
    """The ``1 - 2 alpha`` interval of a truth-level mean difference, from its t-test.

    The standard error is ``|effect| / sqrt(F)`` (``F = t^2``); with no spread between units
    (``F`` infinite) the interval is the point. ``(nan, nan)`` where the test has no standard
    error (fewer than two units, or an effect of exactly 0).
    """
    from scipy.stats import t as t_dist

    if units < 2 or not np.isfinite(effect) or not f_value > 0:
        return math.nan, math.nan
    se = abs(effect) / math.sqrt(f_value) if np.isfinite(f_value) else 0.0
    half = float(t_dist.isf(alpha, units - 1)) * se
    return effect - half, effect + half


def _equivalence(claim: PaperClaim, stats: pd.DataFrame, measure: str) -> tuple[str, str, dict]:
    """An ``equivalent`` claim on one measure: TOST at the truth level against the margin."""
    a, b = claim.arms
    row = _row(stats, claim.preset, a, b, measure)
    low, high = claim.margin_arms
    gain_row = _row(stats, claim.preset, low, high, measure)
    if row is None or gain_row is None:
        return "not run", "", {}
    untestable = _untestable(claim, row)
    if untestable:
        return "not testable", f"not testable: {untestable}; {_paper_test_text(row)}", {}
    suffix = "_final" if claim.at == "final" else ""
    gain = float(getattr(gain_row, f"effect_units{suffix}", np.nan))
    effect, f_value, p = _judge_test(row, claim.at)
    units = _count(row, "units")
    margin = claim.margin_fraction * abs(gain)
    lo, hi = equivalence_interval(effect, f_value, units, claim.alpha)
    means = f"mean {a} {row.mean_a:.4g} vs {b} {row.mean_b:.4g}"
    text = (
        f"{means}; judge (equivalence, two one-sided tests over {units} truths): {b} - {a} = "
        f"{effect:.4g}, {100 * (1 - 2 * claim.alpha):g} % interval [{lo:.4g}, {hi:.4g}] "
        f"against the margin +-{margin:.4g} ({claim.margin_fraction:g} x the range {high} - "
        f"{low} = {gain:.4g}); the difference test: F(1,{max(units - 1, 0)}) = {f_value:.2f}, "
        f"p {format_p(p)}; {_paper_test_text(row)}"
    )
    inside = bool(np.isfinite(lo) and -margin < lo and hi < margin)
    if not np.isfinite(effect) or not margin > 0 or abs(effect) >= margin:
        verdict = "no"
    else:
        verdict = "yes" if inside else "partly"
    facts = {
        "p": p,
        "units": units,
        "holds_at_05": "yes" if verdict == "yes" and claim.alpha <= ALPHA_CONVENTIONAL else "no",
        "paper_test_p": float(row.p),
    }
    return verdict, text, facts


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


def _cause(claim: PaperClaim, verdict: str, judged: list[tuple[str, str, dict]]) -> tuple[str, str]:
    """``(cause, shown_by)`` of a verdict other than ``yes`` (empty for ``yes``)."""
    if verdict in ("yes", "not run"):
        return "", ""
    if verdict == "not testable":
        reasons = [
            m.split("not testable: ", 1)[1].split(";")[0] for v, m, _ in judged if v == verdict
        ]
        return "not testable", reasons[0] if reasons else ""
    if claim.cause is not None:
        return claim.cause, claim.shown_by or ""
    short = [v for v, _, _ in judged if v != "yes"]
    if claim.direction == "equivalent" and short and set(short) == {"partly"}:
        return "insufficient evidence", (
            "the difference is inside the margin, but its 90 % interval over the truths is "
            "not: more ground truths decide it"
        )
    if claim.direction in ("higher", "lower") and short and set(short) == {"partly"}:
        weak = [f for v, _, f in judged if v == "partly"]
        units = min((f.get("units", 0) for f in weak), default=0)
        return "insufficient evidence", (
            f"the right direction, but the judge's test (truths, or domain draws) is not "
            f"significant at "
            f"{claim.alpha:g} with {units} independent units; more ground truths (or domain "
            "draws) decide it, not more seeds"
        )
    return "undetermined", "no cause has been established at this scale"


def judge(claim: PaperClaim, stats: pd.DataFrame, curves: pd.DataFrame) -> Claim:
    """The verdict on one claim (the rules are in the module docstring).

    Args:
        claim: The record.
        stats: :func:`richpref.experiments.statistics.analyze`'s table.
        curves: :func:`curve_means` of the results (used by trend claims only).

    Returns:
        The claim's row of ``claims.csv``; ``cause`` and ``shown_by`` are filled in for every
        verdict but ``yes`` and ``not run``.
    """
    pairwise = claim.direction in ("higher", "lower", "equivalent")

    def one(measure: str) -> tuple[str, str, dict]:
        if claim.direction == "equivalent":
            return _equivalence(claim, stats, measure)
        if pairwise:
            return _pairwise(claim, stats, measure)
        return (*_trend(claim, curves, measure), {})

    judged = [one(m) for m in claim.measures]
    verdicts = [v for v, _, _ in judged]
    verdict = "not testable" if "not testable" in verdicts else _combine(verdicts)
    if verdict == "not run":
        present = set(stats.preset) if not stats.empty else set()
        present |= set(curves.preset) if not curves.empty else set()
        measured = (
            f"preset {claim.preset!r} not run"
            if claim.preset not in present
            else f"arm(s) of {', '.join(claim.arms)} in preset {claim.preset!r} not run"
        )
    else:
        measured = "; ".join(m for _, m, _ in judged)
    cause, shown_by = _cause(claim, verdict, judged)
    facts = [f for _, _, f in judged if f]
    tested = pairwise and verdict not in ("not run", "not testable") and len(facts) == len(judged)
    return Claim(
        claim.id,
        claim.statement,
        claim.paper,
        measured,
        verdict,
        cause,
        shown_by,
        alpha=float(claim.alpha) if claim.alpha is not None else float("nan"),
        alpha_source=claim.alpha_source if claim.alpha is not None else "",
        holds_at_05=(
            ("yes" if all(f["holds_at_05"] == "yes" for f in facts) else "no") if tested else "n/a"
        ),
        units=min((f.get("units", 0) for f in facts), default=0),
        p=_largest(f.get("p") for f in facts),
        paper_test_p=_largest(f.get("paper_test_p") for f in facts),
    )


def _largest(values) -> float:
    """The largest finite value (a claim on several measures holds as its weakest), else NaN."""
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return max(finite) if finite else float("nan")


def per_domain(claim: PaperClaim, results: pd.DataFrame) -> tuple[str, str]:
    """``(across_domains, per_domain)`` of a pairwise claim on several domain draws.

    Each draw is judged alone by the truth-level test at the claim's alpha (yes, partly,
    no); the claim holds *across* domains when the judge over draws (the claim's verdict)
    says yes, *on each draw alone* when every draw's own test does but the few draws do not
    decide the mean effect over draws, and *on some* when only some draws' own tests do.

    Returns:
        Two empty strings for a claim on one domain (or not run).
    """
    if claim.direction not in ("higher", "lower") or results.empty:
        return "", ""
    table = results[results.preset == claim.preset]
    if "domain" not in table or table["domain"].isna().all():
        return "", ""
    table = statistics.with_truth_units(table)
    a, b = claim.arms
    if not {a, b} <= set(table["arm"]):
        return "", ""
    measure = claim.measures[0]
    sign = 1.0 if claim.direction == "higher" else -1.0
    cells, effects, holding = [], [], []
    for draw, rows in table.groupby("domain", sort=True):
        test = statistics.truth_test(rows, measure, a, b, claim.at, alpha=claim.alpha)
        right = sign * test["effect"] > 0
        significant = bool(np.isfinite(test["p"]) and test["p"] < claim.alpha)
        verdict = "yes" if right and significant else ("partly" if right else "no")
        holding += [f"d{draw}"] if verdict == "yes" else []
        effects.append(test["effect"])
        cells.append(
            f"d{draw} {verdict} ({b} - {a} = {test['effect']:.3g}, p {format_p(test['p'])})"
        )
    across = statistics.truth_test(table, measure, a, b, claim.at)
    right = sign * across["effect"] > 0
    if right and np.isfinite(across["p"]) and across["p"] < claim.alpha:
        reading = "holds across domains"
    elif len(holding) == len(effects) > 1:
        reading = (
            f"holds on each draw alone ({', '.join(holding)}); {len(effects)} draws do not "
            "decide the mean effect over draws"
        )
    elif holding:
        reading = f"holds on some domains ({', '.join(holding)})"
    else:
        reading = "no effect shown"
    spread = f"effects' sd over draws {np.std(effects, ddof=1):.3g}" if len(effects) > 1 else ""
    return reading, "; ".join(cells) + (f"; {spread}" if spread else "")


def evaluate(stats: pd.DataFrame, results: pd.DataFrame) -> pd.DataFrame:
    """Every claim's verdict, one row each (with its per-domain reading where it has draws)."""
    curves = curve_means(results)
    rows = []
    for claim in CLAIMS:
        row = asdict(judge(claim, stats, curves))
        if row["reproduces"] not in ("not run", "not testable"):
            row["across_domains"], row["per_domain"] = per_domain(claim, results)
        rows.append(row)
    return pd.DataFrame(rows)


def to_markdown(claims: pd.DataFrame) -> str:
    """A Markdown table of :func:`evaluate`'s output."""
    lines = [
        "| claim | paper | measured | alpha | reproduces | at .05 | cause | shown by |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in claims.itertuples():
        alpha = getattr(row, "alpha", float("nan"))
        alpha = f"{alpha:g}" if isinstance(alpha, float) and np.isfinite(alpha) else ""
        measured, verdict = row.measured, f"**{row.reproduces}**"
        if _cell(getattr(row, "across_domains", "")):
            measured += f"; per domain draw: {row.per_domain}"
            verdict += f": {row.across_domains}"
        lines.append(
            f"| {_cell(row.claim)} | {_cell(row.paper)} | {_cell(measured)} | {alpha} | "
            f"{verdict} | "
            f"{_cell(getattr(row, 'holds_at_05', ''))} | {_cell(row.cause)} | "
            f"{_cell(row.shown_by)} |"
        )
    return "\n".join(lines) + "\n"


def what_the_scale_decides(claims: pd.DataFrame) -> str:
    """A paragraph on what these results can and cannot decide, from the judged units.

    For each number of independent units among the judged claims and each claim level, the
    |t| a paired test needs to pass: with 6 truths, p < 1e-4 needs |t| > 11.2, so a quick-scale
    ``partly`` at that level says little against the claim, and a ``yes`` at .05 on 6 truths
    says the effect is consistent across truths, not that it is large.
    """
    from scipy.stats import t as t_dist

    judged = claims[(claims["units"] > 1) & claims["alpha"].notna()]
    if judged.empty:
        return ""
    parts = []
    for units, group in judged.groupby("units", sort=True):
        needs = ", ".join(
            f"|t| > {t_dist.isf(alpha / 2, units - 1):.3g} at {alpha:g}"
            for alpha in sorted(set(group["alpha"]), reverse=True)
        )
        parts.append(f"{len(group)} claims rest on {units} independent units ({needs})")
    return (
        "**What these results can decide.** Each pairwise claim is judged by the paired test "
        "over its independent units (ground truths; domain draws where there are several), "
        "never by counting seeds or rows: "
        + "; ".join(parts)
        + ". A right direction that misses its level is `partly` with the cause *insufficient "
        "evidence*: more ground truths or domain draws decide it, more seeds do not. The "
        "*at .05* column reads the same judge at the conventional level. Every measured cell "
        "also gives the smallest effect the test detects with 80 % power at .05.\n"
    )


def _cell(value) -> str:
    """A table cell: empty for NaN, with ``|`` escaped so it cannot end the cell."""
    return "" if not isinstance(value, str) else value.replace("|", "\\|")
