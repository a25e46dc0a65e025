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
within) on the per-truth means when the design is balanced. The table as Markdown, both ways,
is :mod:`~richpref.experiments.stats_markdown`'s (re-exported here).

One piece above 500 lines: every test of a pair of arms (rows, runs, truths, domains) reads
the same pairing of the results (:func:`compare`), and the unit of replication is chosen in
one place (:func:`truth_test`); split, the tests could pair the runs differently.

:func:`truth_test` is the test the claims are judged by (:mod:`richpref.experiments.claims`):
the ground truth is what was independently replicated (the seeds of one truth share its
domain, its queries and its answers' structure), so each truth's two arm means, averaged over
its seeds and query counts, form one paired observation, and the test is the paired t-test
over truths, reported as ``F(1, T - 1) = t^2``. In a balanced design it equals
:func:`rm_anova`'s arm effect. Results of several domain draws (a ``domain`` column) make the
domain the unit instead: each domain's mean of its truths' differences, a one-sample t-test
over domains with ``K - 1`` degrees of freedom (the exact test of the mean effect in a
balanced design with domains and truths within them as random levels). A preset on one
ground truth (the authors' design for their skip figures: 100 runs of one truth) has nothing
to replicate but its runs: the unit is then the run, each arm's runs paired by seed (they are
independent draws, so the pairing is only an order), and a verdict is about that truth alone.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from richpref.experiments.stats_markdown import (
    NOTE,
    UNIT_PLURALS,
    format_p,
    from_markdown,
    to_markdown,
    unit_text,
)
from richpref.paper import MEASURES

__all__ = [
    "HIGHER_IS_BETTER",
    "NOTE",
    "UNIT_PLURALS",
    "Comparison",
    "analyze",
    "compare",
    "default_pairs",
    "format_p",
    "from_markdown",
    "identical_streams",
    "mixed_model",
    "pair_facts",
    "rm_anova",
    "run_differences",
    "run_means",
    "run_model",
    "to_markdown",
    "truth_test",
    "unit_differences",
    "unit_text",
    "with_truth_units",
]

HIGHER_IS_BETTER = {"p_truth": True, "close_mass": True, "map_alignment": True, "regret": False}


@dataclass(frozen=True)
class Comparison:
    """One measure compared between two arms of a preset: a row of ``stats.csv``.

    The fields up to ``p_runs`` are the paper-style mixed model (``effect`` … ``p``), the
    repeated-measures ANOVA (``anova_*``) and the per-run model (``*_runs``). The judge's test
    (:func:`truth_test`) follows: ``unit`` (``"truth"``; ``"domain"`` with several draws;
    ``"run"`` with one truth),
    ``units``, ``effect_units`` (mean of b - a over units), ``F_units``, ``df_units``,
    ``p_units``, ``wins_units`` / ``below_units`` (units where b's mean is above / below
    a's; ties count in neither), ``mde_units`` (the effect
    it detects with 80 % power at .05), the same at the last query (``*_final``), ``truths`` and
    ``domains``. Then what tells whether the arms can differ at all: ``skips_a``/``skips_b``
    (skipped feature answers), ``answers_a``/``answers_b`` (rich answers) and
    ``identical_streams`` (the same queries and answers in every run).
    """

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
    unit: str = "truth"
    units: int = 0
    effect_units: float = math.nan
    F_units: float = math.nan
    df_units: int = 0
    p_units: float = math.nan
    wins_units: int = 0
    below_units: int = 0
    mde_units: float = math.nan
    effect_units_final: float = math.nan
    F_units_final: float = math.nan
    p_units_final: float = math.nan
    truths: int = 0
    domains: int = 1
    skips_a: int = 0
    skips_b: int = 0
    answers_a: int = 0
    answers_b: int = 0
    identical_streams: bool = False

    @property
    def b_better(self) -> bool:
        """Whether arm b scores better on average (lower regret, higher otherwise)."""
        better = self.mean_b > self.mean_a
        return better if HIGHER_IS_BETTER[self.measure] else self.mean_b < self.mean_a


def with_truth_units(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with one ``truth`` label per independent ground truth.

    A preset run on several domain draws (a ``domain`` column) has truths that are indices
    into different hypothesis sets, so index 7 of draw 0 and of draw 1 are different truths:
    their ``truth`` becomes ``"draw:index"``. A table whose ``domain`` is absent or empty
    (NaN: a preset on one domain, concatenated with others) comes back without the column.
    """
    if "domain" not in table:
        return table
    if table["domain"].isna().all():
        return table.drop(columns="domain")
    if table["domain"].isna().any():
        raise ValueError("a preset's results mix runs with and without a domain draw.")
    out = table.copy()
    out["domain"] = out["domain"].astype(int)
    if out["domain"].nunique() > 1:
        out["truth"] = out["domain"].astype(str) + ":" + out["truth"].astype(str)
    return out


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


UNITS = ("truth", "domain", "run")
"""The independent units of :func:`truth_test`: ground truths, domain draws when the results
hold several (a ``domain`` column), or runs when they hold one truth of one domain."""


def unit_differences(
    table: pd.DataFrame, measure: str, arm_a: str, arm_b: str, at: str = "curve average"
) -> pd.DataFrame:
    """Per ground truth (within its domain), arm b's mean minus arm a's.

    Args:
        table: one preset's results.
        measure: the measure.
        arm_a: the reference arm.
        arm_b: the arm the claim is about.
        at: ``"curve average"`` (each arm's mean over its seeds and every query count) or
            ``"final"`` (over its seeds at the last query count).

    Returns:
        One row per (domain, truth) both arms ran: columns ``domain``, ``truth``, ``a``,
        ``b`` and ``difference`` (``b - a``).
    """
    return _differences(table, measure, arm_a, arm_b, at, ["domain", "truth"])


def _differences(
    table: pd.DataFrame, measure: str, arm_a: str, arm_b: str, at: str, keys: list[str]
) -> pd.DataFrame:
    """Arm b's mean minus arm a's per group of ``keys`` (domain 0 where there is no column)."""
    data = _pair(table, arm_a, arm_b)
    if at == "final":
        data = data[data["step"] == data["step"].max()]
    if "domain" not in data:
        data = data.assign(domain=0)
    means = data.groupby([*keys, "arm"])[measure].mean().unstack("arm")
    means = means.dropna().rename(columns={arm_a: "a", arm_b: "b"})[["a", "b"]]
    means["difference"] = means["b"] - means["a"]
    return means.reset_index()


def run_differences(
    table: pd.DataFrame, measure: str, arm_a: str, arm_b: str, at: str = "curve average"
) -> pd.DataFrame:
    """Per seed (within its domain and truth), arm b's run mean minus arm a's.

    Args:
        table: one preset's results.
        measure: the measure.
        arm_a: the reference arm.
        arm_b: the arm the claim is about.
        at: ``"curve average"`` (each run's mean over every query count) or ``"final"``
            (its value at the last query count).

    Returns:
        One row per (domain, truth, seed) both arms ran: columns ``domain``, ``truth``,
        ``seed``, ``a``, ``b`` and ``difference`` (``b - a``).
    """
    return _differences(table, measure, arm_a, arm_b, at, ["domain", "truth", "seed"])


def _one_sample(values: np.ndarray, alpha: float = 0.05) -> dict:
    """t-test of ``mean(values) = 0`` as ``F(1, n-1)``, with the effect detectable at ``alpha``.

    Returns:
        ``effect``, ``F``, ``df``, ``p`` and ``mde``: the smallest true mean difference the
        test detects with 80 % power at ``alpha`` (two-sided), given the values' spread.
    """
    from scipy.stats import t as t_dist

    n = len(values)
    effect = float(values.mean()) if n else math.nan
    out = {"effect": effect, "F": math.nan, "df": max(n - 1, 0), "p": math.nan, "mde": math.nan}
    if n < 2:
        return out
    sd = float(values.std(ddof=1))
    if not sd > 0:
        if effect != 0:  # every unit moved by the same amount: no doubt left about the sign
            out.update(F=math.inf, p=0.0, mde=0.0)
        return out
    t = effect / (sd / math.sqrt(n))
    critical = t_dist.isf(alpha / 2, n - 1) + t_dist.isf(0.2, n - 1)
    out.update(F=t * t, p=float(2 * t_dist.sf(abs(t), n - 1)), mde=critical * sd / math.sqrt(n))
    return out


def truth_test(
    table: pd.DataFrame,
    measure: str,
    arm_a: str,
    arm_b: str,
    at: str = "curve average",
    alpha: float = 0.05,
) -> dict:
    """The judge's test: arm b against arm a with the ground truth (or domain) as the unit.

    With one domain, the paired t-test over truths of their per-truth means; with several
    (a ``domain`` column), the one-sample t-test over domains of each domain's mean
    difference over its truths; with one domain and one truth, the paired t-test over runs
    matched by seed (see the module docstring).

    Args:
        table: one preset's results.
        measure: the measure.
        arm_a: the reference arm.
        arm_b: the arm the claim is about.
        at: ``"curve average"`` or ``"final"`` (see :func:`unit_differences`).
        alpha: the level at which ``mde`` (the detectable effect) is computed.

    Returns:
        ``unit`` (``"truth"``, ``"domain"`` or ``"run"``), ``units`` (their number),
        ``effect`` (mean of b - a), ``F`` = t^2, ``df`` = units - 1, ``p`` (two-sided; NaN
        without spread or with fewer than two units), ``wins`` / ``below`` (units where b's
        mean is above / below a's), ``mde``, ``truths`` and ``domains``.
    """
    diffs = unit_differences(table, measure, arm_a, arm_b, at)
    domains = int(diffs["domain"].nunique())
    if domains > 1:
        unit = "domain"
        values = diffs.groupby("domain")["difference"].mean().to_numpy()
    elif len(diffs) == 1:
        unit = "run"
        values = run_differences(table, measure, arm_a, arm_b, at)["difference"].to_numpy()
    else:
        unit = "truth"
        values = diffs["difference"].to_numpy()
    test = _one_sample(values, alpha)
    return {
        "unit": unit,
        "units": len(values),
        **test,
        "wins": int((values > 0).sum()),
        "below": int((values < 0).sum()),
        "truths": len(diffs),
        "domains": domains,
    }


def _answer_counts(data: pd.DataFrame, arm: str) -> tuple[int, int]:
    """``(skipped feature answers, answers)`` of an arm's runs (rich arms; else ``(0, 0)``)."""
    rows = data[data["arm"] == arm]
    if "skips" not in rows or "query_type" not in rows or (rows["query_type"] != "rich").any():
        return 0, 0
    keys = [k for k in ("domain", "truth", "seed") if k in rows]
    last = rows.sort_values("step").groupby(keys).tail(1)
    return int(last["skips"].sum()), int(last["step"].sum())


def identical_streams(table: pd.DataFrame, arm_a: str, arm_b: str) -> bool:
    """Whether both arms are one process: the same queries, answers and measures in every run.

    Runs are matched by (domain, truth, seed); ``False`` when the answer columns are absent
    or the arms' runs differ. (The same answers alone do not make two learners the same: one
    may update on them differently.)
    """
    data = _pair(table, arm_a, arm_b)
    columns = ["query", "choice", "feature", *(m for m in MEASURES if m in data)]
    if not set(columns) <= set(data.columns):
        return False
    keys = [k for k in ("domain", "truth", "seed", "step") if k in data]
    a = data[data["arm"] == arm_a].sort_values(keys)[keys + columns].reset_index(drop=True)
    b = data[data["arm"] == arm_b].sort_values(keys)[keys + columns].reset_index(drop=True)
    if len(a) != len(b) or len(a) == 0:
        return False
    return bool(a.equals(b))


def pair_facts(table: pd.DataFrame, arm_a: str, arm_b: str) -> dict:
    """What tells whether two arms can differ at all (the same for every measure).

    Returns:
        ``skips_a``, ``answers_a``, ``skips_b``, ``answers_b`` (:class:`Comparison`) and
        ``identical_streams`` (:func:`identical_streams`).
    """
    data = _pair(table, arm_a, arm_b)
    return {
        **dict(zip(("skips_a", "answers_a"), _answer_counts(data, arm_a), strict=True)),
        **dict(zip(("skips_b", "answers_b"), _answer_counts(data, arm_b), strict=True)),
        "identical_streams": identical_streams(table, arm_a, arm_b),
    }


def compare(
    table: pd.DataFrame, measure: str, arm_a: str, arm_b: str, facts: dict | None = None
) -> Comparison:
    """Every test and the means of one measure for two arms of one preset's results.

    Args:
        table: one preset's results.
        measure: the measure compared.
        arm_a: the reference arm.
        arm_b: the arm the comparison is about.
        facts: :func:`pair_facts` of the two arms, if already computed (one per pair).
    """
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
        **_unit_columns(table, measure, arm_a, arm_b),
        **(facts if facts is not None else pair_facts(table, arm_a, arm_b)),
    )


def _unit_columns(table: pd.DataFrame, measure: str, arm_a: str, arm_b: str) -> dict:
    """:func:`truth_test` over the curve and at the last query, as :class:`Comparison` fields."""
    curve = truth_test(table, measure, arm_a, arm_b)
    final = truth_test(table, measure, arm_a, arm_b, at="final")
    return {
        "unit": curve["unit"],
        "units": curve["units"],
        "effect_units": curve["effect"],
        "F_units": curve["F"],
        "df_units": curve["df"],
        "p_units": curve["p"],
        "wins_units": curve["wins"],
        "below_units": curve["below"],
        "mde_units": curve["mde"],
        "effect_units_final": final["effect"],
        "F_units_final": final["F"],
        "p_units_final": final["p"],
        "truths": curve["truths"],
        "domains": curve["domains"],
    }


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
        ("comparison", "no-skip"),
        ("comparison", "skip-modeled"),
        ("rich-betaf_s=2.5", "rich-betaf_s=1"),
        ("rich-betaf_s=2.5", "rich-betaf_s=0.5"),
        ("skip-allowed", "skip-modeled"),
        ("skip-allowed", "skip-modeled-eq10"),
        ("comparison", "rich-oracle"),
        ("comparison", "rich-plain-vr"),
        ("rich-plain-vr", "rich"),
        *(
            (f"{user}-{a}", f"{user}-{b}")
            for user in ("never", "eq8")
            for a, b in (("vr", "eq10"), ("eq10", "eq10-lik"), ("eq10-lik", "eq10-lik-eps0.06"))
        ),
        ("never-vr", "eq8-vr"),
        ("never-vr", "never-eq10-lik"),
        *(
            (f"user-{factor}x-fixed{suffix}", f"user-{factor}x-online{suffix}")
            for suffix in ("", "-information_gain")
            for factor in ("0.5", "1", "2")
        ),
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
        results = with_truth_units(results)
        for arm_a, arm_b in default_pairs(sorted(results["arm"].unique())):
            pair = results[results["arm"].isin([arm_a, arm_b])]  # every test reads these alone
            facts = pair_facts(pair, arm_a, arm_b)
            for measure in MEASURES:
                rows.append(asdict(compare(pair, measure, arm_a, arm_b, facts)))
    return pd.DataFrame(rows)
