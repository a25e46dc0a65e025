"""The user study's analysis (paper Section 6): Likert ANOVAs, validation choices, beta MLE.

* **Validation ratings** (Table 1): for each item, a repeated-measures ANOVA with the
  learning method (rich vs comparison) as the within-subjects factor. Each participant's
  ratings are averaged over their validation situations first, so the test has
  ``(1, n - 1)`` degrees of freedom for ``n`` participants. (The paper reports F(1, 175),
  which treats every rating as an independent observation; that pseudo-replication
  overstates the evidence, so we do not copy it. The per-rating means are reported too.)
* **Validation choices**: the share of situations in which the rich method's trajectory was
  chosen, overall and per participant, with a two-sided sign test of the per-participant
  majority against one half.
* **Post-study items** (Table 2): mean, standard deviation and count.
* **Beta MLE** (eq. 11-12) from each participant's training answers: the reference weights
  theta* are the MAP of a belief updated with all of the participant's answers (both blocks,
  each under its block's model; a real participant's true weights are unknown); beta_c is
  estimated separately from the comparison block and from the rich block, and beta_f from the
  rich block given the rich block's beta_c, as in the paper's pilot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from richpref.driving.pool import DrivingDomain
from richpref.driving.world import FEATURE_NAMES
from richpref.experiments.figures import save
from richpref.experiments.statistics import format_p
from richpref.learning import (
    NO_FEATURE,
    estimate_beta_c,
    estimate_beta_f,
    observation_log_likelihood,
)
from richpref.study.config import BLOCKS, POST_ITEMS, VALIDATION_ITEMS, StudyConfig
from richpref.study.service import Answer

METHODS = ("rich", "comparison")


@dataclass
class StudyAnalysis:
    """The analysis tables.

    Attributes:
        likert: one row per Table 1 item: means, F, degrees of freedom, p, participants.
        choices: one row per participant: situations answered, share choosing rich.
        choice_summary: overall share choosing rich and the sign test.
        post: one row per Table 2 item: mean, sd, n.
        betas: one row per participant: beta_c (comparison block), beta_c and beta_f
            (rich block), answers used, skips.
    """

    likert: pd.DataFrame
    choices: pd.DataFrame
    choice_summary: dict
    post: pd.DataFrame
    betas: pd.DataFrame


def likert_anova(validation: pd.DataFrame) -> pd.DataFrame:
    """A repeated-measures ANOVA per Table 1 item, method as the within factor.

    Args:
        validation: the ``validation`` export (one row per shown situation).

    Returns:
        One row per item, with ``F``, ``df_num``, ``df_den``, ``p`` (NaN with fewer than two
        complete participants or no variance) and the per-rating means of each method.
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
    """Mean, standard deviation and count of each Table 2 item."""
    return pd.DataFrame(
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


def beta_estimates(
    training: pd.DataFrame, domain: DrivingDomain, config: StudyConfig
) -> pd.DataFrame:
    """Each participant's beta MLE (eq. 11-12) from their training answers.

    Args:
        training: the ``training`` export.
        domain: the study's driving domain.
        config: the study's config (the blocks' models, for the reference weights).

    Returns:
        One row per participant with at least one answer in each block.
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
                    else FEATURE_NAMES.index(r.feature),
                )
                for r in table.itertuples()
            ]
            queries = [a.query_index for a in parsed[block]]
            log_lik = observation_log_likelihood(
                config.model(block),
                domain.hypotheses,
                domain.delta_phi[queries],
                np.array([a.choice for a in parsed[block]]),
                np.array([NO_FEATURE if a.feature is None else a.feature for a in parsed[block]]),
            )
            log_belief = log_belief + log_lik.sum(axis=0)  # eq. 2 with a uniform prior
        reference = domain.hypotheses[int(np.argmax(log_belief))]
        comparison, rich = parsed["comparison"], parsed["rich"]
        beta_c_comparison = estimate_beta_c(
            domain.delta_phi[[a.query_index for a in comparison]],
            np.array([a.choice for a in comparison]),
            reference,
        ).beta
        rich_delta = domain.delta_phi[[a.query_index for a in rich]]
        rich_choices = np.array([a.choice for a in rich])
        beta_c_rich = estimate_beta_c(rich_delta, rich_choices, reference).beta
        features = np.array([NO_FEATURE if a.feature is None else a.feature for a in rich])
        beta_f = estimate_beta_f(
            rich_delta,
            rich_choices,
            features,
            reference,
            beta_c_rich,
            feature_score=config.rich_model.feature_score,
        ).beta
        rows.append(
            {
                "participant": code,
                "beta_c_comparison": beta_c_comparison,
                "beta_c_rich": beta_c_rich,
                "beta_f": beta_f,
                "comparison_answers": len(comparison),
                "rich_answers": len(rich),
                "skips": int((features == NO_FEATURE).sum()),
            }
        )
    return pd.DataFrame(
        rows,
        columns=[
            "participant",
            "beta_c_comparison",
            "beta_c_rich",
            "beta_f",
            "comparison_answers",
            "rich_answers",
            "skips",
        ],
    )


def analyze_tables(
    tables: dict[str, pd.DataFrame], domain: DrivingDomain | None, config: StudyConfig
) -> StudyAnalysis:
    """The whole analysis from the tables of :func:`~richpref.study.service.export_tables`.

    The beta estimates need ``domain``; without it they are empty.
    """
    choices, summary = validation_choices(tables["validation"])
    betas = (
        beta_estimates(tables["training"], domain, config) if domain is not None else pd.DataFrame()
    )
    return StudyAnalysis(
        likert_anova(tables["validation"]),
        choices,
        summary,
        post_summary(tables["post"]),
        betas,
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
    axes[2].bar(np.arange(len(post)), post["mean"], yerr=post["sd"], color="#2ca02c", capsize=3)
    axes[2].set_xticks(np.arange(len(post)), post["item"])
    axes[2].set_ylim(1, 7)
    axes[2].set_title("Post-study items (Table 2)", fontsize=9)
    betas = analysis.betas
    if not betas.empty:
        columns = ["beta_c_comparison", "beta_c_rich", "beta_f"]
        axes[3].boxplot([betas[c] for c in columns], tick_labels=["βc comp.", "βc rich", "βf"])
        axes[3].set_yscale("log")
    axes[3].set_title("β MLE per participant (eq. 11-12)", fontsize=9)
    fig.tight_layout()
    return fig


def to_markdown(analysis: StudyAnalysis) -> str:
    """The analysis as a Markdown report."""
    lines = ["# User study analysis", ""]
    lines += [
        "## Validation ratings (Table 1): repeated-measures ANOVA, method within subjects",
        "",
        "Ratings are averaged per participant and method before the test (df = 1, n - 1).",
        "",
        "| item | statement | mean rich | mean comparison | F | df | p |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in analysis.likert.itertuples():
        df = "n/a" if np.isnan(r.F) else f"{r.df_num:.0f}, {r.df_den:.0f}"
        f_value = "n/a" if np.isnan(r.F) else f"{r.F:.2f}"
        p = "n/a" if np.isnan(r.p) else format_p(r.p)
        lines.append(
            f"| {r.item} | {r.text} | {r.mean_rich:.2f} | {r.mean_comparison:.2f} | "
            f"{f_value} | {df} | {p} |"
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
            "β_c = 1.6 (comparison), 5.65 (rich), β_f = 2.5.",
            "",
            "| | median | mean |",
            "|---|---|---|",
        ]
        for column in ("beta_c_comparison", "beta_c_rich", "beta_f"):
            lines.append(f"| {column} | {b[column].median():.2f} | {b[column].mean():.2f} |")
        lines.append(f"\nSkipped feature answers: {b['skips'].sum()} of {b['rich_answers'].sum()}.")
    lines += ["", "![study](study.png)", ""]
    return "\n".join(lines)


def write(analysis: StudyAnalysis, out: str | Path) -> list[Path]:
    """Writes the tables (CSV), ``study_report.md`` and the figure (PNG, PDF) to ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in ("likert", "choices", "post", "betas"):
        path = out / f"{name}.csv"
        getattr(analysis, name).to_csv(path, index=False)
        written.append(path)
    pd.DataFrame([analysis.choice_summary]).to_csv(out / "choice_summary.csv", index=False)
    written.append(out / "choice_summary.csv")
    written += save(figure(analysis), out / "study")
    (out / "study_report.md").write_text(to_markdown(analysis))
    written.append(out / "study_report.md")
    return written
