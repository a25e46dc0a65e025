"""The user study's analysis (paper Section 6): Likert ANOVAs, validation choices, beta MLE.

The analysis compares two of the study's blocks, a :class:`Contrast`: the paper's
comparison-only block (the baseline) and its rich block (the treatment). Every column is
named by the blocks' names (``mean_rich``, ``share_rich``, ``beta_c_comparison``), so a
study of other blocks is analysed the same way. The tables are here; the report and the
figure are :mod:`~richpref.study.report`'s. (One piece a little above 500 lines: each of
Section 6's tables is one function of the same :class:`Contrast`.)

* **Who is analysed**: finished participants (``completed_at`` set) only, as in the paper;
  simulated participants (``participants.simulated``) are excluded unless asked for, so
  simulated and real answers are never pooled silently. The report opens with the counts.
* **Validation ratings** (Table 1): for each item, a repeated-measures ANOVA with the
  learning method (the block: rich vs comparison) as the within-subjects factor. Each participant's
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

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from richpref.domains.domain import Domain
from richpref.learning import NO_FEATURE, belief, estimate_beta_c, estimate_beta_f
from richpref.learning.beta import DEFAULT_GRID, BetaEstimate
from richpref.study._synthesis import stored_delta_phi
from richpref.study.answers import Answer
from richpref.study.blocks import COMPARISON, RICH, Block, block_kind
from richpref.study.config import (
    LIKERT_POINTS,
    POST_ITEMS,
    STATUSES,
    VALIDATION_ITEMS,
    StudyConfig,
)
from richpref.study.protocol import item_statements, served_questionnaires

LIKERT_RANGE = (1, LIKERT_POINTS)
"""The Likert scale's range: error bars are clipped to it."""
UPPER, LOWER, UNIDENTIFIED = "upper", "lower", "unidentified"


class Contrast(NamedTuple):
    """The two blocks the analysis compares, by name: the paper's are comparison and rich.

    Attributes:
        baseline: the block the other is compared with (the paper's comparison-only block).
        treatment: the block whose learner is tested (the paper's rich block); the shares of
            validation choices are for it.
    """

    baseline: Block
    treatment: Block

    @classmethod
    def of(cls, config: StudyConfig) -> Contrast:
        """A two-block study's blocks as ``(baseline, treatment)``, in the config's order.

        Raises:
            ValueError: for a study of more than two blocks (choose the pair to compare).
        """
        if len(config.blocks) != 2:
            raise ValueError(
                f"the analysis compares two blocks and this study runs {list(config.blocks)}: "
                "pass contrast=Contrast(baseline, treatment)."
            )
        return cls(*config.blocks)

    @property
    def blocks(self) -> tuple[Block, Block]:
        """``(baseline, treatment)``."""
        return (self.baseline, self.treatment)

    @property
    def feature_block(self) -> Block | None:
        """The block whose answers estimate beta_f: the treatment if it asks a feature."""
        for block in (self.treatment, self.baseline):
            if block_kind(block).asks_feature:
                return block
        return None

    def beta_estimates(self) -> tuple[str, ...]:
        """The names of the beta estimates: ``beta_c_{block}`` of each, and ``beta_f``."""
        return (*(f"beta_c_{block}" for block in self.blocks), "beta_f")

    def beta_columns(self) -> tuple[str, ...]:
        """The columns of :func:`beta_estimates`' table."""
        names = self.beta_estimates()
        return (
            "participant",
            *names,
            *(f"{name}_at_bound" for name in names),
            *(f"{block}_answers" for block in self.blocks),
            "skips",
        )


PAPER_CONTRAST = Contrast(COMPARISON.name, RICH.name)
"""The paper's comparison: rich queries against comparison-only queries."""
BETA_ESTIMATES = PAPER_CONTRAST.beta_estimates()
BETA_COLUMNS = PAPER_CONTRAST.beta_columns()


@dataclass
class StudyAnalysis:
    """The analysis tables.

    Attributes:
        likert: one row per Table 1 item: each block's mean (``mean_{block}``), F, degrees
            of freedom, p, participants.
        choices: one row per participant: situations answered, the share choosing the
            treatment block (``share_{treatment}``).
        choice_summary: the overall share choosing the treatment and the sign test.
        post: one row per Table 2 item: mean, sd, n and the figure's error bar
            (``bar_low``, ``bar_high``: mean +- sd clipped to the Likert scale).
        betas: one row per participant: beta_c of each block (``beta_c_{block}``), beta_f
            (from the block that asks features), whether each is at a grid bound
            (``*_at_bound``), answers used, skips.
        sample: one row per participant in the database: ``simulated``, ``status``,
            ``finished``, ``analysed`` and ``excluded`` (``withdrawn``, ``unfinished``,
            ``simulated``, ``pilot``, ``test`` or empty).
        counts: ``participants``, ``analysed``, ``withdrawn``, ``unfinished``,
            ``simulated`` (finished simulated participants), ``pilot`` and ``test``
            (finished ones of each),
            ``include_simulated`` and ``include_statuses``.
        contrast: the two blocks compared.
    """

    likert: pd.DataFrame
    choices: pd.DataFrame
    choice_summary: dict
    post: pd.DataFrame
    betas: pd.DataFrame
    sample: pd.DataFrame = field(default_factory=pd.DataFrame)
    counts: dict = field(default_factory=dict)
    contrast: Contrast = PAPER_CONTRAST


def select_participants(
    participants: pd.DataFrame,
    *,
    include_simulated: bool = False,
    include_statuses: Iterable[str] = ("real",),
) -> tuple[pd.DataFrame, dict]:
    """Who is analysed: finished participants, real ones only unless asked for more.

    Args:
        participants: the ``participants`` export (``participant``, ``simulated``,
            ``status``, ``completed_at``; an export without ``status`` is all real).
        include_simulated: also analyse finished simulated participants.
        include_statuses: the statuses analysed (:data:`~richpref.study.config.STATUSES`):
            real participants only by default, not the lab's pilot runs and tests.

    Returns:
        ``(sample, counts)`` as in :class:`StudyAnalysis`. A withdrawn participant (kept
        flagged by the protocol) is never analysed and counts as withdrawn; an unfinished one
        counts as unfinished whatever else they are, and a finished simulated one as
        simulated whatever their status, so ``participants = analysed + withdrawn +
        unfinished + excluded simulated + excluded pilots + excluded tests``.

    Raises:
        ValueError: for a status that is not one of ``STATUSES``.
    """
    include_statuses = tuple(include_statuses)
    unknown = sorted(set(include_statuses) - set(STATUSES))
    if unknown:
        raise ValueError(f"unknown statuses {unknown}: choose among {', '.join(STATUSES)}.")
    finished = participants["completed_at"].notna().to_numpy(dtype=bool)
    simulated = participants["simulated"].fillna(False).astype(bool).to_numpy()
    status = (
        participants["status"].fillna("real").to_numpy(dtype=str)
        if "status" in participants
        else np.full(len(participants), "real")
    )
    wanted = np.isin(status, include_statuses)
    withdrawn = (
        participants["withdrawn_at"].notna().to_numpy(dtype=bool)
        if "withdrawn_at" in participants
        else np.zeros(len(participants), dtype=bool)
    )
    analysed = finished & ~withdrawn & (include_simulated | ~simulated) & (simulated | wanted)
    excluded = np.where(
        withdrawn,
        "withdrawn",
        np.where(
            ~finished,
            "unfinished",
            np.where(analysed, "", np.where(simulated, "simulated", status)),
        ),
    )
    sample = pd.DataFrame(
        {
            "participant": participants["participant"].to_numpy(),
            "simulated": simulated,
            "status": status,
            "finished": finished,
            "analysed": analysed,
            "excluded": excluded,
        }
    )
    people = finished & ~simulated & ~withdrawn
    counts = {
        "participants": len(sample),
        "analysed": int(analysed.sum()),
        "withdrawn": int(withdrawn.sum()),
        "unfinished": int((~finished & ~withdrawn).sum()),
        "simulated": int((finished & simulated & ~withdrawn).sum()),
        "include_simulated": bool(include_simulated),
        **{name: int((people & (status == name)).sum()) for name in STATUSES if name != "real"},
        "include_statuses": include_statuses,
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


_UNIDENTIFIED_ESTIMATE = BetaEstimate(
    beta=np.nan, grid=DEFAULT_GRID, log_likelihood=np.zeros(len(DEFAULT_GRID))
)
"""beta_f of a contrast with no block that asks a feature: nothing identifies it."""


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


def likert_anova(validation: pd.DataFrame, contrast: Contrast = PAPER_CONTRAST) -> pd.DataFrame:
    """A repeated-measures ANOVA per Table 1 item, the block as the within factor.

    Args:
        validation: the ``validation`` export (one row per shown situation); only the items
            that showed both of ``contrast``'s blocks count.
        contrast: the two blocks compared.

    Returns:
        One row per item, with ``F``, ``df_num``, ``df_den``, ``p`` (NaN with fewer than two
        complete participants or no variance), the per-rating means of each block
        (``mean_{block}``), and the paper's test with every rating pair as a unit:
        ``F_ratings``, ``df_ratings`` (pairs - 1) and ``p_ratings`` (NaN with fewer than two
        pairs or no variance).
    """
    baseline, treatment = contrast.blocks
    answered = _compared(validation, contrast)
    rows = []
    for k, text in enumerate(VALIDATION_ITEMS, start=1):
        long = pd.concat(
            [
                pd.DataFrame(
                    {
                        "participant": answered["participant"],
                        "method": block,
                        "rating": answered[f"{block}_q{k}"].astype(float),
                    }
                )
                for block in (treatment, baseline)
            ]
        )
        row = {"item": f"Q{k}", "text": text}
        row |= {
            f"{stat}_{block}": getattr(long.loc[long.method == block, "rating"], stat)()
            for block in (treatment, baseline)
            for stat in ("mean", "std")
        }
        row |= {
            "participants": answered["participant"].nunique(),
            "ratings": len(answered),
            "F": np.nan,
            "df_num": np.nan,
            "df_den": np.nan,
            "p": np.nan,
        }
        pairs = (
            answered[f"{treatment}_q{k}"].astype(float) - answered[f"{baseline}_q{k}"].astype(float)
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
        if len(differences) >= 2 and (differences[treatment] - differences[baseline]).std() > 0:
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


def validation_choices(
    validation: pd.DataFrame, contrast: Contrast = PAPER_CONTRAST
) -> tuple[pd.DataFrame, dict]:
    """The share of validation choices for the treatment block, per participant and overall.

    Only the items that showed both of ``contrast``'s blocks count. The per-participant
    table's share and the summary's are ``share_{treatment}``; the summary's count of
    participants choosing it in most of their situations is
    ``participants_preferring_{treatment}``.
    """
    treatment = contrast.treatment
    share, preferring = f"share_{treatment}", f"participants_preferring_{treatment}"
    answered = _compared(validation, contrast)
    per = (
        answered.assign(chose=answered["chosen"] == treatment)
        .groupby("participant")["chose"]
        .agg(situations="size", **{share: "mean"})
        .reset_index()
    )
    majority = per[per[share] != 0.5]
    wins = int((majority[share] > 0.5).sum())
    summary = {
        "situations": len(answered),
        share: float((answered["chosen"] == treatment).mean()) if len(answered) else np.nan,
        "participants": len(per),
        preferring: wins,
        "sign_test_p": (
            float(stats.binomtest(wins, len(majority), 0.5).pvalue) if len(majority) else np.nan
        ),
    }
    return per, summary


def _compared(validation: pd.DataFrame, contrast: Contrast) -> pd.DataFrame:
    """The answered validation items that showed both of ``contrast``'s blocks (rated both)."""
    answered = validation.dropna(subset=["chosen"])
    columns = [f"{block}_q1" for block in contrast.blocks]
    missing = [c for c in columns if c not in answered.columns]
    if missing:
        raise ValueError(f"the validation table has no {missing}: no item shows those blocks.")
    return answered.dropna(subset=columns)


def questionnaire_texts(protocols: pd.DataFrame | None) -> list[str]:
    """Each post-study item's statement, by number, over the protocols a study served.

    Item k's text is its statement, or its statements joined by `` / `` where protocols
    differ; Table 2's items stand in for participants from before protocols were stored.

    Args:
        protocols: the export's ``protocols`` table (its ``text`` column), or None.
    """
    texts = [] if protocols is None else protocols["text"]
    return [" / ".join(item) for item in item_statements(served_questionnaires(texts))]


def post_summary(post: pd.DataFrame, texts: Sequence[str] = POST_ITEMS) -> pd.DataFrame:
    """Mean, standard deviation and count of each post-study item, and the figure's error bar.

    Args:
        post: the export's ``post`` table (``q1`` ... ``qN``).
        texts: each item's statement (:func:`questionnaire_texts`); items beyond them are
            summarised without a text where anyone answered them.

    ``bar_low`` and ``bar_high`` are mean +- sd clipped to the Likert scale
    (:func:`likert_error_bars`); NaN with fewer than two answers.
    """
    numbers = sorted(int(c[1:]) for c in post.columns if re.fullmatch(r"q\d+", c))
    table = pd.DataFrame(
        [
            {
                "item": f"Q{k}",
                "text": texts[k - 1] if k <= len(texts) else "",
                "mean": post[f"q{k}"].astype(float).mean(),
                "sd": post[f"q{k}"].astype(float).std(),
                "n": int(post[f"q{k}"].notna().sum()),
            }
            for k in numbers
            if k <= len(texts) or post[f"q{k}"].notna().any()
        ],
        columns=["item", "text", "mean", "sd", "n"],
    )
    table["bar_low"], table["bar_high"] = likert_error_bars(table["mean"], table["sd"])
    return table


def beta_estimates(
    training: pd.DataFrame,
    domain: Domain,
    config: StudyConfig,
    contrast: Contrast = PAPER_CONTRAST,
) -> pd.DataFrame:
    """Each participant's beta MLE (eq. 11-12) from their training answers.

    Args:
        training: the ``training`` export (its ``synthesised`` column, when present, gives
            synthesised queries' ``delta_phi``; pool queries use the domain's).
        domain: the study's domain (any kind).
        config: the study's config (the blocks' models, for the reference weights).
        contrast: the two blocks whose answers are used: beta_c from each, beta_f from the
            one that asks features (:attr:`Contrast.feature_block`; NaN, ``unidentified``,
            when neither does).

    Returns:
        One row per participant with at least one answer in each block (columns
        :meth:`Contrast.beta_columns`: :data:`BETA_COLUMNS` for the paper's).
        ``<estimate>_at_bound`` is :func:`beta_bound`'s verdict: at ``upper`` or ``lower``
        the value is the grid's edge, a bound on the MLE rather than the MLE; an
        ``unidentified`` estimate is NaN.
    """
    answered = training.dropna(subset=["choice"])
    rows = []
    for code, answers in answered.groupby("participant", sort=False):
        blocks = {
            b: answers[answers["block"] == b].sort_values("position") for b in contrast.blocks
        }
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
        estimates = {
            f"beta_c_{block}": estimate_beta_c(
                answered_delta_phi(parsed[block], domain),
                np.array([a.choice for a in parsed[block]]),
                reference,
            )
            for block in contrast.blocks
        }
        rich = parsed.get(contrast.feature_block, [])
        features = np.array([NO_FEATURE if a.feature is None else a.feature for a in rich])
        estimates["beta_f"] = (
            estimate_beta_f(
                answered_delta_phi(rich, domain),
                np.array([a.choice for a in rich]),
                features,
                reference,
                estimates[f"beta_c_{contrast.feature_block}"].beta,
                feature_score=config.model(contrast.feature_block).feature_score,
            )
            if rich
            else _UNIDENTIFIED_ESTIMATE
        )
        bounds = {name: beta_bound(estimate) for name, estimate in estimates.items()}
        rows.append(
            {"participant": code}
            | {
                name: np.nan if bounds[name] == UNIDENTIFIED else estimate.beta
                for name, estimate in estimates.items()
            }
            | {f"{name}_at_bound": bound for name, bound in bounds.items()}
            | {f"{block}_answers": len(parsed[block]) for block in contrast.blocks}
            | {"skips": int((features == NO_FEATURE).sum())}
        )
    return pd.DataFrame(rows, columns=list(contrast.beta_columns()))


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
    include_statuses: Iterable[str] = ("real",),
    contrast: Contrast | None = None,
) -> StudyAnalysis:
    """The whole analysis from the tables of :func:`~richpref.study.service.export_tables`.

    Only the participants :func:`select_participants` keeps are analysed: finished ones,
    simulated ones only with ``include_simulated``, and pilots and tests only when
    ``include_statuses`` names them.

    Args:
        tables: the export (``participants``, ``training``, ``validation``, ``post``).
        domain: the study's domain (any kind); without it the beta estimates are empty.
        config: the study's config.
        include_simulated: also analyse (finished) simulated participants.
        include_statuses: the statuses analysed (real participants only by default).
        contrast: the two blocks to compare; by default a two-block study's blocks
            (:meth:`Contrast.of`).

    Returns:
        The analysis, with the sample and its counts.

    Raises:
        ValueError: for a study of more than two blocks and no ``contrast``.
    """
    contrast = contrast or Contrast.of(config)
    sample, counts = select_participants(
        tables["participants"],
        include_simulated=include_simulated,
        include_statuses=include_statuses,
    )
    kept = set(sample.loc[sample["analysed"], "participant"])
    kept_tables = {
        name: tables[name][tables[name]["participant"].isin(kept)]
        for name in ("training", "validation", "post")
    }
    validation = kept_tables["validation"]
    if "apart" in validation:  # how many analysed items showed drives a person cannot tell apart
        counts = counts | {
            "validation_items": int(validation["answered_at"].notna().sum()),
            "validation_not_apart": int(
                (validation["answered_at"].notna() & validation["apart"].eq(False)).sum()
            ),
            "validation_unmeasured": int(
                (validation["answered_at"].notna() & validation["apart"].isna()).sum()
            ),
        }
    choices, summary = validation_choices(kept_tables["validation"], contrast)
    betas = (
        beta_estimates(kept_tables["training"], domain, config, contrast)
        if domain is not None
        else pd.DataFrame(columns=list(contrast.beta_columns()))
    )
    return StudyAnalysis(
        likert_anova(kept_tables["validation"], contrast),
        choices,
        summary,
        post_summary(kept_tables["post"], questionnaire_texts(tables.get("protocols"))),
        betas,
        sample,
        counts,
        contrast,
    )
