"""The paper's analysis of the simulations (Section 5): effect of the query type on each measure.

For two arms of a preset and one measure, :func:`mixed_model` fits a linear mixed model with
the arm as fixed effect, the number of queries as a covariate and the ground truth as a random
effect (statsmodels ``MixedLM``), and reports the arm's Wald test as ``F(1, df) = z^2`` with
``df = n - (number of fixed effects)``, the way the paper reports ``F(1, 778)``. Like the
paper's, that model treats every (run, query count) row as independent although the rows of one
run are strongly correlated, so its p-values are optimistic. :func:`run_model` is the honest
test beside it: the same comparison on one row per run (the run's mean over its curve), with the
ground truth as the random effect. A mixed model with runs nested in ground truths (a variance
component per run) gives nearly the same test but takes about 2 s per comparison at paper scale
(800 runs of 41 rows) against 0.04 s, which would add minutes to the paper run.
:func:`rm_anova` runs the repeated-measures ANOVA (ground truth as subject, arm and query count
within) on the per-truth means when the design is balanced.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from richpref.paper import MEASURES

HIGHER_IS_BETTER = {"p_truth": True, "close_mass": True, "map_alignment": True, "regret": False}


@dataclass(frozen=True)
class Comparison:
    """One measure compared between two arms of a preset."""

    preset: str
    measure: str
    arm_a: str
    arm_b: str
    n: int
    mean_a: float
    mean_b: float
    final_a: float
    final_b: float
    effect: float
    se: float
    F: float
    df1: int
    df2: int
    p: float
    anova_F: float
    anova_df1: float
    anova_df2: float
    anova_p: float
    runs: int
    se_runs: float
    F_runs: float
    df_runs: int
    p_runs: float

    @property
    def b_better(self) -> bool:
        """Whether arm b scores better on average (lower regret, higher otherwise)."""
        better = self.mean_b > self.mean_a
        return better if HIGHER_IS_BETTER[self.measure] else self.mean_b < self.mean_a


def _pair(table: pd.DataFrame, arm_a: str, arm_b: str) -> pd.DataFrame:
    data = table[table["arm"].isin([arm_a, arm_b])].copy()
    missing = {arm_a, arm_b} - set(data["arm"])
    if missing:
        raise ValueError(f"no results for arm(s) {sorted(missing)}; have {sorted(set(table.arm))}.")
    data["treatment"] = (data["arm"] == arm_b).astype(float)
    return data


def mixed_model(table: pd.DataFrame, measure: str, arm_a: str, arm_b: str) -> dict:
    """``measure ~ treatment + step + (1 | truth)``: the effect of arm b over arm a.

    Returns:
        ``effect`` (coefficient of arm b), ``se``, ``F`` = z^2, ``df1`` = 1, ``df2``, ``p``.
    """
    data = _pair(table, arm_a, arm_b)
    n = len(data)
    if data[measure].std() == 0 or data["truth"].nunique() < 2:
        return {"effect": 0.0, "se": math.nan, "F": math.nan, "df1": 1, "df2": n - 3, "p": math.nan}
    effect, se, p = _treatment_fit(f"{measure} ~ treatment + step", data)
    z = effect / se if se > 0 else math.inf
    p = p if np.isfinite(p) else math.nan
    return {"effect": effect, "se": se, "F": z * z, "df1": 1, "df2": n - 3, "p": p}


def _treatment_fit(formula: str, data: pd.DataFrame) -> tuple[float, float, float]:
    """``formula`` as a linear mixed model with the ground truth as random intercept.

    Returns:
        The ``treatment`` coefficient, its standard error and its p-value (REML, falling back
        to ML with Powell's method where REML fails).
    """
    import statsmodels.formula.api as smf

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence chatter on degenerate (oracle) data
        model = smf.mixedlm(formula, data, groups=data["truth"])
        try:
            fit = model.fit(reml=True, method=["lbfgs", "powell"])
        except (np.linalg.LinAlgError, ValueError):
            fit = model.fit(reml=False, method=["powell"])
    return (
        float(fit.params["treatment"]),
        float(fit.bse["treatment"]),
        float(fit.pvalues["treatment"]),
    )


def run_means(table: pd.DataFrame, measure: str, arm_a: str, arm_b: str) -> pd.DataFrame:
    """One row per run (arm, truth, seed) of two arms, with the run's mean of ``measure``.

    Returns:
        Columns ``arm``, ``truth``, ``seed``, ``treatment`` and ``measure`` (the mean over the
        run's query counts).
    """
    data = _pair(table, arm_a, arm_b)
    return data.groupby(["arm", "truth", "seed"], as_index=False, sort=True).agg(
        treatment=("treatment", "first"), **{measure: (measure, "mean")}
    )


def run_model(table: pd.DataFrame, measure: str, arm_a: str, arm_b: str) -> dict:
    """``run mean ~ treatment + (1 | truth)`` on :func:`run_means`: arm b's effect, run by run.

    Each run's curve counts once, so the rows of one run no longer pose as independent
    observations. In a balanced design the effect equals :func:`mixed_model`'s (the run means
    average out the query count); only its standard error is honest.

    Returns:
        ``runs`` (number of runs), ``se_runs``, ``F_runs`` = z^2, ``df_runs`` = runs - 2 and
        ``p_runs`` from ``F(1, df_runs)`` (NaN when the measure does not vary).
    """
    from scipy.stats import f as f_dist

    data = run_means(table, measure, arm_a, arm_b)
    runs = len(data)
    nan = {"runs": runs, "se_runs": math.nan, "F_runs": math.nan, "df_runs": runs - 2}
    if data[measure].std() == 0 or data["truth"].nunique() < 2 or runs < 4:
        return {**nan, "p_runs": math.nan}
    effect, se, _ = _treatment_fit(f"{measure} ~ treatment", data)
    if not (np.isfinite(se) and se > 0):
        return {**nan, "p_runs": math.nan}
    F = (effect / se) ** 2
    return {**nan, "se_runs": se, "F_runs": F, "p_runs": float(f_dist.sf(F, 1, runs - 2))}


def rm_anova(table: pd.DataFrame, measure: str, arm_a: str, arm_b: str) -> dict:
    """Repeated-measures ANOVA of ``measure`` on the per-(truth, arm, step) means.

    Returns:
        ``anova_F``, ``anova_df1``, ``anova_df2``, ``anova_p`` for the arm factor (NaN when the
        design is not balanced or the measure does not vary).
    """
    from statsmodels.stats.anova import AnovaRM

    data = _pair(table, arm_a, arm_b)
    means = data.groupby(["truth", "arm", "step"], as_index=False)[measure].mean()
    nan = {"anova_F": math.nan, "anova_df1": math.nan, "anova_df2": math.nan, "anova_p": math.nan}
    cells = means.groupby("truth").size()
    if cells.nunique() != 1 or means["truth"].nunique() < 2 or means[measure].std() == 0:
        return nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = AnovaRM(means, measure, "truth", within=["arm", "step"]).fit()
        except ValueError:
            return nan
    row = result.anova_table.loc["arm"]
    return {
        "anova_F": float(row["F Value"]),
        "anova_df1": float(row["Num DF"]),
        "anova_df2": float(row["Den DF"]),
        "anova_p": float(row["Pr > F"]),
    }


def compare(table: pd.DataFrame, measure: str, arm_a: str, arm_b: str) -> Comparison:
    """Both tests and the means of one measure for two arms of one preset's results."""
    data = _pair(table, arm_a, arm_b)
    final = data[data["step"] == data["step"].max()]
    means = data.groupby("arm")[measure].mean()
    finals = final.groupby("arm")[measure].mean()
    return Comparison(
        preset=str(data["preset"].iloc[0]),
        measure=measure,
        arm_a=arm_a,
        arm_b=arm_b,
        n=len(data),
        mean_a=float(means[arm_a]),
        mean_b=float(means[arm_b]),
        final_a=float(finals[arm_a]),
        final_b=float(finals[arm_b]),
        **mixed_model(table, measure, arm_a, arm_b),
        **rm_anova(table, measure, arm_a, arm_b),
        **run_model(table, measure, arm_a, arm_b),
    )


def default_pairs(arms: list[str]) -> list[tuple[str, str]]:
    """The comparisons the paper makes between a preset's arms (those present)."""
    candidates = [
        ("comparison", "rich"),
        ("comparison-betac=5.65", "rich"),
        ("rich", "rich-signed"),
        ("comparison-information_gain", "rich-information_gain"),
        ("comparison-random", "rich-random"),
        ("rich-random", "rich"),
        ("rich-information_gain", "rich"),
        ("rich", "rich-disagreement"),
        ("no-skip", "skip-allowed"),
        ("skip-allowed", "skip-modeled"),
        ("skip-allowed", "skip-modeled-eq10"),
        ("comparison", "rich-oracle"),
        *(
            (f"{query}{suffix}", f"{query}{suffix}-synthesised")
            for query in ("comparison", "rich")
            for suffix in ("", "-information_gain")
        ),
    ]
    pairs = [(a, b) for a, b in candidates if a in arms and b in arms]
    pairs += [("comparison", arm) for arm in arms if arm.startswith("rich-betaf_s=")]
    return pairs


def analyze(table: pd.DataFrame) -> pd.DataFrame:
    """Every default comparison of every preset in ``table``, one row per (pair, measure)."""
    rows = []
    for _, results in table.groupby("preset", sort=True):
        for arm_a, arm_b in default_pairs(sorted(results["arm"].unique())):
            for measure in MEASURES:
                rows.append(asdict(compare(results, measure, arm_a, arm_b)))
    return pd.DataFrame(rows)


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
    "*Mixed model (rows)* is the paper's test: every (run, query count) row counts as an "
    "observation, so its p-values are optimistic. *Per-run model* fits one row per run (its "
    "mean over the curve, ground truth as random effect): the honest p-value."
)


def to_markdown(stats: pd.DataFrame, note: bool = True) -> str:
    """A Markdown table of :func:`analyze`'s output, with :data:`NOTE` under it if ``note``."""
    lines = [
        "| preset | measure | arm a | arm b | mean a | mean b | final a | final b | "
        "mixed model (rows) | per-run model | RM ANOVA |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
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
            f"{anova} |"
        )
    if note:
        lines += ["", NOTE]
    return "\n".join(lines) + "\n"
