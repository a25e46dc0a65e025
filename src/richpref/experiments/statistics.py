"""The paper's analysis of the simulations (Section 5): effect of the query type on each measure.

For two arms of a preset and one measure, :func:`mixed_model` fits a linear mixed model with
the arm as fixed effect, the number of queries as a covariate and the ground truth as a random
effect (statsmodels ``MixedLM``), and reports the arm's Wald test as ``F(1, df) = z^2`` with
``df = n - (number of fixed effects)``, the way the paper reports ``F(1, 778)``.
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
    import statsmodels.formula.api as smf

    data = _pair(table, arm_a, arm_b)
    n = len(data)
    if data[measure].std() == 0 or data["truth"].nunique() < 2:
        return {"effect": 0.0, "se": math.nan, "F": math.nan, "df1": 1, "df2": n - 3, "p": math.nan}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence chatter on degenerate (oracle) data
        model = smf.mixedlm(f"{measure} ~ treatment + step", data, groups=data["truth"])
        try:
            fit = model.fit(reml=True, method=["lbfgs", "powell"])
        except (np.linalg.LinAlgError, ValueError):
            fit = model.fit(reml=False, method=["powell"])
    effect, se = float(fit.params["treatment"]), float(fit.bse["treatment"])
    z = effect / se if se > 0 else math.inf
    p = float(fit.pvalues["treatment"]) if np.isfinite(fit.pvalues["treatment"]) else math.nan
    return {"effect": effect, "se": se, "F": z * z, "df1": 1, "df2": n - 3, "p": p}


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
        ("no-skip", "skip-allowed"),
        ("skip-allowed", "skip-modeled"),
        ("comparison", "rich-oracle"),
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


def to_markdown(stats: pd.DataFrame) -> str:
    """A Markdown table of :func:`analyze`'s output."""
    lines = [
        "| preset | measure | arm a | arm b | mean a | mean b | final a | final b | "
        "mixed model | RM ANOVA |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in stats.itertuples():
        mixed = f"F(1,{row.df2}) = {row.F:.2f}, p {format_p(row.p)}"
        anova = (
            f"F({row.anova_df1:.0f},{row.anova_df2:.0f}) = {row.anova_F:.2f}, "
            f"p {format_p(row.anova_p)}"
            if np.isfinite(row.anova_F)
            else "n/a"
        )
        lines.append(
            f"| {row.preset} | {row.measure} | {row.arm_a} | {row.arm_b} | {row.mean_a:.4g} | "
            f"{row.mean_b:.4g} | {row.final_a:.4g} | {row.final_b:.4g} | {mixed} | {anova} |"
        )
    return "\n".join(lines) + "\n"
