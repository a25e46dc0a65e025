"""The user study's analysis (paper Section 6): Likert ANOVAs, validation choices, beta MLE.

* **Who is analysed**: finished participants (``completed_at`` set) only, as in the paper;
  simulated participants (``participants.simulated``) are excluded unless asked for, so
  simulated and real answers are never pooled silently. The report opens with the counts.
* **Validation ratings** (Table 1): for each item, a repeated-measures ANOVA with the
  learning method (rich vs comparison) as the within-subjects factor. Each participant's
  ratings are averaged over their validation situations first, so the test has
  ``(1, n - 1)`` degrees of freedom for ``n`` participants. (The paper reports F(1, 175),
  which treats every rating as an independent observation; that pseudo-replication
  overstates the evidence, so it does not decide. It is reported beside the participant-level
  test, labelled as the paper's: the paired t-test over every (participant, situation) pair
  of ratings, ``F(1, pairs - 1) = t^2``. The per-rating means are reported too.)
* **Validation choices**: the share of situations in which the rich method's trajectory was
  chosen, overall and per participant, with a two-sided sign test of the per-participant
  majority against one half.
* **Post-study items** (Table 2): mean, standard deviation and count. The figure's error bars
  are mean +- sd clipped to the Likert scale (1-7), so they never leave it.
* **Beta MLE** (eq. 11-12) from each participant's training answers: the reference weights
  theta* are the MAP of a belief updated with all of the participant's answers (both blocks,
  each under its block's model; a real participant's true weights are unknown); beta_c is
  estimated separately from the comparison block and from the rich block, and beta_f from the
  rich block given the rich block's beta_c, as in the paper's pilot. The MLE is a grid search
  (0.01 to 100); an estimate on the grid's edge only says the MLE is at least (or at most)
  that value, so it is flagged (``*_at_bound``: ``upper`` or ``lower``) and reported as a bound
  (``>= 100``). A flat likelihood (a rich block of skips only, for beta_f) identifies nothing:
  the estimate is NaN and flagged ``unidentified``. Every answer counts with its own query's
  feature difference: the pool's ``delta_phi[query_index]``, or a synthesised query's stored
  ``delta_phi`` (the ``training`` export's ``synthesised`` column).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from richpref import paper
from richpref.domains.domain import Domain
from richpref.experiments.figures import save
from richpref.experiments.statistics import format_p
from richpref.learning import NO_FEATURE, belief, estimate_beta_c, estimate_beta_f
from richpref.learning.beta import DEFAULT_GRID, BetaEstimate
from richpref.study._synthesis import stored_delta_phi
from richpref.study.answers import Answer
from richpref.study.config import (
    BLOCKS,
    LIKERT_POINTS,
    POST_ITEMS,
    VALIDATION_ITEMS,
    StudyConfig,
)

METHODS = ("rich", "comparison")
LIKERT_RANGE = (1, LIKERT_POINTS)
"""The Likert scale's range: error bars are clipped to it."""
BETA_ESTIMATES = ("beta_c_comparison", "beta_c_rich", "beta_f")
BETA_COLUMNS = (
    "participant",
    *BETA_ESTIMATES,
    *(f"{name}_at_bound" for name in BETA_ESTIMATES),
    "comparison_answers",
    "rich_answers",
    "skips",
)
UPPER, LOWER, UNIDENTIFIED = "upper", "lower", "unidentified"


@dataclass
class StudyAnalysis:
    """The analysis tables.

    Attributes:
        likert: one row per Table 1 item: means, F, degrees of freedom, p, participants.
        choices: one row per participant: situations answered, share choosing rich.
        choice_summary: overall share choosing rich and the sign test.
        post: one row per Table 2 item: mean, sd, n and the figure's error bar
            (``bar_low``, ``bar_high``: mean +- sd clipped to the Likert scale).
        betas: one row per participant: beta_c (comparison block), beta_c and beta_f
            (rich block), whether each is at a grid bound (``*_at_bound``), answers used,
            skips.
        sample: one row per participant in the database: ``simulated``, ``finished``,
            ``analysed`` and ``excluded`` (``unfinished``, ``simulated`` or empty).
        counts: ``participants``, ``analysed``, ``unfinished``, ``simulated`` (finished
            simulated participants) and ``include_simulated``.
    """

    likert: pd.DataFrame
    choices: pd.DataFrame
    choice_summary: dict
    post: pd.DataFrame
    betas: pd.DataFrame
    sample: pd.DataFrame = field(default_factory=pd.DataFrame)
    counts: dict = field(default_factory=dict)


def select_participants(
    participants: pd.DataFrame, *, include_simulated: bool = False
) -> tuple[pd.DataFrame, dict]:
    """Who is analysed: finished participants, real ones only unless ``include_simulated``.

    Args:
        participants: the ``participants`` export (``participant``, ``simulated``,
            ``completed_at``).
        include_simulated: also analyse finished simulated participants.

    Returns:
        ``(sample, counts)`` as in :class:`StudyAnalysis`. An unfinished participant counts
        as unfinished whether simulated or not, so
        ``participants = analysed + unfinished (+ simulated when excluded)``.
    """
    finished = participants["completed_at"].notna().to_numpy(dtype=bool)
    simulated = participants["simulated"].fillna(False).astype(bool).to_numpy()
    analysed = finished & (include_simulated | ~simulated)
    excluded = np.where(~finished, "unfinished", np.where(analysed, "", "simulated"))
    sample = pd.DataFrame(
        {
            "participant": participants["participant"].to_numpy(),
            "simulated": simulated,
            "finished": finished,
            "analysed": analysed,
            "excluded": excluded,
        }
    )
    counts = {
        "participants": len(sample),
        "analysed": int(analysed.sum()),
        "unfinished": int((~finished).sum()),
        "simulated": int((finished & simulated).sum()),
        "include_simulated": bool(include_simulated),
    }
    return sample, counts


def likert_error_bars(
    mean: np.ndarray, spread: np.ndarray, scale: tuple[float, float] = LIKERT_RANGE
) -> tuple[np.ndarray, np.ndarray]:
    """The limits of ``mean +- spread``, clipped to the Likert scale.

    Args:
        mean: the means, shape ``(n,)``.
        spread: the half-widths (an sd, a CI's half-width), shape ``(n,)``; NaN gives NaN.
        scale: the scale's lowest and highest points.

    Returns:
        ``(low, high)``, each shape ``(n,)`` and within ``scale``.
    """
    mean = np.asarray(mean, dtype=float)
    spread = np.asarray(spread, dtype=float)
    return np.clip(mean - spread, *scale), np.clip(mean + spread, *scale)


def beta_bound(estimate: BetaEstimate) -> str:
    """Where a grid-search estimate lies: ``upper``/``lower`` bound, ``unidentified`` or ``""``.

    Args:
        estimate: the result of :func:`~richpref.learning.estimate_beta_c` or
            :func:`~richpref.learning.estimate_beta_f`.

    Returns:
        ``unidentified`` when the log-likelihood is the same over the whole grid, ``upper``
        or ``lower`` when the maximiser is the grid's largest or smallest value (the MLE is
        then at least or at most that value), else ``""``.
    """
    curve = np.asarray(estimate.log_likelihood)
    if np.all(curve == curve[0]):
        return UNIDENTIFIED
    if estimate.beta >= np.max(estimate.grid):
        return UPPER
    if estimate.beta <= np.min(estimate.grid):
        return LOWER
    return ""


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


def likert_anova(validation: pd.DataFrame) -> pd.DataFrame:
    """A repeated-measures ANOVA per Table 1 item, method as the within factor.

    Args:
        validation: the ``validation`` export (one row per shown situation).

    Returns:
        One row per item, with ``F``, ``df_num``, ``df_den``, ``p`` (NaN with fewer than two
        complete participants or no variance), the per-rating means of each method, and the
        paper's test with every rating pair as a unit: ``F_ratings``, ``df_ratings`` (pairs
        - 1) and ``p_ratings`` (NaN with fewer than two pairs or no variance).
    """
    answered = validation.dropna(subset=["chosen"])
    rows = []
    for k, text in enumerate(VALIDATION_ITEMS, start=1):
        long = pd.concat(
            [
                pd.DataFrame(
                    {
                        "participant": answered["participant"],
                        "method": method,
                        "rating": answered[f"{method}_q{k}"].astype(float),
                    }
                )
                for method in METHODS
            ]
        )
        row = {
            "item": f"Q{k}",
            "text": text,
            "mean_rich": long.loc[long.method == "rich", "rating"].mean(),
            "mean_comparison": long.loc[long.method == "comparison", "rating"].mean(),
            "participants": answered["participant"].nunique(),
            "ratings": len(answered),
            "F": np.nan,
            "df_num": np.nan,
            "df_den": np.nan,
            "p": np.nan,
        }
        pairs = (
            answered[f"rich_q{k}"].astype(float) - answered[f"comparison_q{k}"].astype(float)
        ).dropna()
        row |= {"F_ratings": np.nan, "df_ratings": np.nan, "p_ratings": np.nan}
        if len(pairs) >= 2 and pairs.std() > 0:
            paired = stats.ttest_1samp(pairs, 0.0)
            row |= {
                "F_ratings": float(paired.statistic**2),
                "df_ratings": float(len(pairs) - 1),
                "p_ratings": float(paired.pvalue),
            }
        per_person = long.groupby(["participant", "method"], as_index=False)["rating"].mean()
        differences = per_person.pivot(index="participant", columns="method", values="rating")
        if len(differences) >= 2 and (differences["rich"] - differences["comparison"]).std() > 0:
            table = AnovaRM(per_person, "rating", "participant", within=["method"]).fit()
            test = table.anova_table.iloc[0]
            row |= {
                "F": float(test["F Value"]),
                "df_num": float(test["Num DF"]),
                "df_den": float(test["Den DF"]),
                "p": float(test["Pr > F"]),
            }
        rows.append(row)
    return pd.DataFrame(rows)


def validation_choices(validation: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    """The share of validation choices for the rich method, per participant and overall."""
    answered = validation.dropna(subset=["chosen"])
    per = (
        answered.assign(rich=answered["chosen"] == "rich")
        .groupby("participant")["rich"]
        .agg(situations="size", share_rich="mean")
        .reset_index()
    )
    majority = per[per["share_rich"] != 0.5]
    wins = int((majority["share_rich"] > 0.5).sum())
    summary = {
        "situations": len(answered),
        "share_rich": float((answered["chosen"] == "rich").mean()) if len(answered) else np.nan,
        "participants": len(per),
        "participants_preferring_rich": wins,
        "sign_test_p": (
            float(stats.binomtest(wins, len(majority), 0.5).pvalue) if len(majority) else np.nan
        ),
    }
    return per, summary


def post_summary(post: pd.DataFrame) -> pd.DataFrame:
    """Mean, standard deviation and count of each Table 2 item, and the figure's error bar.

    ``bar_low`` and ``bar_high`` are mean +- sd clipped to the Likert scale
    (:func:`likert_error_bars`); NaN with fewer than two answers.
    """
    table = pd.DataFrame(
        [
            {
                "item": f"Q{k}",
                "text": text,
                "mean": post[f"q{k}"].astype(float).mean(),
                "sd": post[f"q{k}"].astype(float).std(),
                "n": int(post[f"q{k}"].notna().sum()),
            }
            for k, text in enumerate(POST_ITEMS, start=1)
        ]
    )
    table["bar_low"], table["bar_high"] = likert_error_bars(table["mean"], table["sd"])
    return table


def beta_estimates(training: pd.DataFrame, domain: Domain, config: StudyConfig) -> pd.DataFrame:
    """Each participant's beta MLE (eq. 11-12) from their training answers.

    Args:
        training: the ``training`` export (its ``synthesised`` column, when present, gives
            synthesised queries' ``delta_phi``; pool queries use the domain's).
        domain: the study's domain (any kind).
        config: the study's config (the blocks' models, for the reference weights).

    Returns:
        One row per participant with at least one answer in each block (columns
        :data:`BETA_COLUMNS`). ``<estimate>_at_bound`` is :func:`beta_bound`'s verdict: at
        ``upper`` or ``lower`` the value is the grid's edge, a bound on the MLE rather than
        the MLE; an ``unidentified`` estimate is NaN.
    """
    answered = training.dropna(subset=["choice"])
    rows = []
    for code, answers in answered.groupby("participant", sort=False):
        blocks = {b: answers[answers["block"] == b].sort_values("position") for b in BLOCKS}
        if any(table.empty for table in blocks.values()):
            continue
        log_belief = np.zeros(domain.hypotheses.shape[0])
        parsed = {}
        for block, table in blocks.items():
            parsed[block] = [
                Answer(
                    int(r.query_index),
                    0 if r.choice == "A" else 1,
                    None
                    if r.feature in (None, "unknown") or pd.isna(r.feature)
                    else domain.feature_names.index(r.feature),
                    _synthesised(getattr(r, "synthesised", None)),
                )
                for r in table.itertuples()
            ]
            log_belief = log_belief + belief.replay(  # eq. 2 with a uniform prior, per block
                config.model(block),
                domain.hypotheses,
                answered_delta_phi(parsed[block], domain),
                np.arange(len(parsed[block])),
                [a.choice for a in parsed[block]],
                [NO_FEATURE if a.feature is None else a.feature for a in parsed[block]],
            )
        reference = domain.hypotheses[int(np.argmax(log_belief))]
        comparison, rich = parsed["comparison"], parsed["rich"]
        estimates = {
            "beta_c_comparison": estimate_beta_c(
                answered_delta_phi(comparison, domain),
                np.array([a.choice for a in comparison]),
                reference,
            )
        }
        rich_delta = answered_delta_phi(rich, domain)
        rich_choices = np.array([a.choice for a in rich])
        estimates["beta_c_rich"] = estimate_beta_c(rich_delta, rich_choices, reference)
        features = np.array([NO_FEATURE if a.feature is None else a.feature for a in rich])
        estimates["beta_f"] = estimate_beta_f(
            rich_delta,
            rich_choices,
            features,
            reference,
            estimates["beta_c_rich"].beta,
            feature_score=config.rich_model.feature_score,
        )
        bounds = {name: beta_bound(estimate) for name, estimate in estimates.items()}
        rows.append(
            {"participant": code}
            | {
                name: np.nan if bounds[name] == UNIDENTIFIED else estimate.beta
                for name, estimate in estimates.items()
            }
            | {f"{name}_at_bound": bound for name, bound in bounds.items()}
            | {
                "comparison_answers": len(comparison),
                "rich_answers": len(rich),
                "skips": int((features == NO_FEATURE).sum()),
            }
        )
    return pd.DataFrame(rows, columns=list(BETA_COLUMNS))


def answered_delta_phi(answers: list[Answer], domain: Domain) -> np.ndarray:
    """Each answered query's own feature difference, ``(n, d)``.

    A pool query's is ``domain.delta_phi[query_index]``; a synthesised one's (``synthesised``
    set) the ``delta_phi`` stored with it.
    """
    rows = [
        np.asarray(stored_delta_phi(a.synthesised))
        if a.synthesised is not None
        else domain.delta_phi[a.query_index]
        for a in answers
    ]
    return np.array(rows, dtype=np.float64).reshape(len(answers), domain.delta_phi.shape[1])


def _synthesised(cell) -> str | None:
    """A ``synthesised`` cell of the export: the JSON, or None (empty, NaN) for a pool query."""
    return cell if isinstance(cell, str) and cell else None


def analyze_tables(
    tables: dict[str, pd.DataFrame],
    domain: Domain | None,
    config: StudyConfig,
    *,
    include_simulated: bool = False,
) -> StudyAnalysis:
    """The whole analysis from the tables of :func:`~richpref.study.service.export_tables`.

    Only the participants :func:`select_participants` keeps are analysed: finished ones,
    and simulated ones only with ``include_simulated``.

    Args:
        tables: the export (``participants``, ``training``, ``validation``, ``post``).
        domain: the study's domain (any kind); without it the beta estimates are empty.
        config: the study's config.
        include_simulated: also analyse (finished) simulated participants.

    Returns:
        The analysis, with the sample and its counts.
    """
    sample, counts = select_participants(
        tables["participants"], include_simulated=include_simulated
    )
    kept = set(sample.loc[sample["analysed"], "participant"])
    kept_tables = {
        name: tables[name][tables[name]["participant"].isin(kept)]
        for name in ("training", "validation", "post")
    }
    choices, summary = validation_choices(kept_tables["validation"])
    betas = (
        beta_estimates(kept_tables["training"], domain, config)
        if domain is not None
        else pd.DataFrame(columns=list(BETA_COLUMNS))
    )
    return StudyAnalysis(
        likert_anova(kept_tables["validation"]),
        choices,
        summary,
        post_summary(kept_tables["post"]),
        betas,
        sample,
        counts,
    )


def figure(analysis: StudyAnalysis) -> Figure:
    """Validation ratings by method, choices per participant, post-study means, betas."""
    fig = Figure(figsize=(13, 3.6))
    axes = fig.subplots(1, 4)
    likert = analysis.likert
    x = np.arange(len(likert))
    for offset, method, color in ((-0.2, "rich", "#1f77b4"), (0.2, "comparison", "#ff7f0e")):
        axes[0].bar(x + offset, likert[f"mean_{method}"], 0.4, label=method, color=color)
    axes[0].set_xticks(x, likert["item"])
    axes[0].set_ylim(1, 7)
    axes[0].set_title("Validation ratings (Table 1)", fontsize=9)
    axes[0].legend(fontsize=8)
    choices = analysis.choices
    axes[1].bar(np.arange(len(choices)), choices["share_rich"], color="#1f77b4")
    axes[1].axhline(0.5, color="grey", lw=1, ls="--")
    axes[1].set_ylim(0, 1)
    axes[1].set_xticks(np.arange(len(choices)), choices["participant"], rotation=90, fontsize=6)
    axes[1].set_title("Share of validation choices for rich", fontsize=9)
    post = analysis.post
    low, high = likert_error_bars(post["mean"], post["sd"])
    mean = post["mean"].to_numpy(dtype=float)
    yerr = np.nan_to_num(np.vstack([mean - low, high - mean]))  # no bar without an sd
    axes[2].bar(np.arange(len(post)), mean, yerr=yerr, color="#2ca02c", capsize=3)
    axes[2].set_xticks(np.arange(len(post)), post["item"])
    axes[2].set_ylim(*LIKERT_RANGE)
    axes[2].set_ylabel(f"mean ± sd, clipped to {LIKERT_RANGE[0]} to {LIKERT_RANGE[1]}", fontsize=8)
    axes[2].set_title("Post-study items (Table 2)", fontsize=9)
    betas = analysis.betas
    if not betas.empty:
        values = [betas[c].dropna().astype(float) for c in BETA_ESTIMATES]
        axes[3].boxplot(values, tick_labels=["βc comp.", "βc rich", "βf"])
        for bound in (float(DEFAULT_GRID[0]), float(DEFAULT_GRID[-1])):
            axes[3].axhline(bound, color="grey", lw=1, ls=":")
        axes[3].set_yscale("log")
        axes[3].set_ylabel("β (dotted: the grid's bounds)", fontsize=8)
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
        f"- {_people(counts['unfinished'])} unfinished (no completion time): excluded.",
        f"- {_people(simulated)} simulated (finished): "
        + (
            "included (`--include-simulated`)."
            if included
            else "excluded (`--include-simulated` includes them)."
        ),
        "",
    ]
    if included and simulated:
        lines += [
            "**Simulated and real participants are pooled below**; simulated ratings are a "
            "stand-in, not a model of people.",
            "",
        ]
    return lines


def to_markdown(analysis: StudyAnalysis) -> str:
    """The analysis as a Markdown report: the sample's counts first, then each table."""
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
        "| item | statement | mean rich | mean comparison | F | df | p | "
        "the paper's test (every rating pair) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in analysis.likert.itertuples():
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
            f"| {r.item} | {r.text} | {r.mean_rich:.2f} | {r.mean_comparison:.2f} | "
            f"{f_value} | {df} | {p} | {papers} |"
        )
    s = analysis.choice_summary
    p = "n/a" if np.isnan(s["sign_test_p"]) else format_p(s["sign_test_p"])
    lines += [
        "",
        "## Validation choices",
        "",
        f"The rich method's trajectory was chosen in {s['share_rich']:.0%} of "
        f"{s['situations']} situations (the paper: 74 %). "
        f"{s['participants_preferring_rich']} of {s['participants']} participants chose it "
        f"in most of their situations (sign test: p {p}).",
        "",
        "## Post-study questionnaire (Table 2)",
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
        for column in BETA_ESTIMATES:
            flag = b[f"{column}_at_bound"]
            lines.append(
                f"| {column} | {_median_beta(b[column], flag)} | {(flag == UPPER).sum()} | "
                f"{(flag == LOWER).sum()} | {(flag == UNIDENTIFIED).sum()} |"
            )
        lines.append(f"\nSkipped feature answers: {b['skips'].sum()} of {b['rich_answers'].sum()}.")
        lines += [
            "",
            "| participant | β_c comparison | β_c rich | β_f | skips |",
            "|---|---|---|---|---|",
        ]
        for r in b.to_dict("records"):
            values = " | ".join(format_beta(r[c], r[f"{c}_at_bound"]) for c in BETA_ESTIMATES)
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
