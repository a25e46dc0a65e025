"""The quantitative and directional claims of the paper's Section 5, checked against our runs.

Each claim names the preset, arms and measure it rests on, what the paper reports, what we
measured and whether it reproduces. A claim whose preset was not run is reported as such. No
threshold here was tuned to make a claim pass: directions and significance levels are the
paper's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from richpref.experiments.statistics import HIGHER_IS_BETTER, format_p
from richpref.paper import PILOT_BETA_C_RICH


@dataclass(frozen=True)
class Claim:
    """One claim and its verdict."""

    id: str
    claim: str
    paper: str
    measured: str
    reproduces: str  # "yes", "no", "partly", "not run"


def _row(stats: pd.DataFrame, preset: str, a: str, b: str, measure: str):
    rows = stats[
        (stats.preset == preset)
        & (stats.arm_a == a)
        & (stats.arm_b == b)
        & (stats.measure == measure)
    ]
    return None if rows.empty else rows.iloc[0]


def _better(row) -> bool:
    if HIGHER_IS_BETTER[row.measure]:
        return row.mean_b > row.mean_a
    return row.mean_b < row.mean_a


def _significant_claim(stats, cid, text, paper, preset, a, b, measure, alpha) -> Claim:
    row = _row(stats, preset, a, b, measure)
    if row is None:
        return Claim(cid, text, paper, f"preset {preset!r} not run", "not run")
    measured = (
        f"mean {a} {row.mean_a:.4g} vs {b} {row.mean_b:.4g} (after the last query "
        f"{row.final_a:.4g} vs {row.final_b:.4g}); mixed model F(1,{row.df2}) = {row.F:.2f}, "
        f"p {format_p(row.p)}"
    )
    direction = _better(row)
    significant = np.isfinite(row.p) and row.p < alpha
    verdict = "yes" if direction and significant else ("partly" if direction else "no")
    return Claim(cid, text, paper, measured, verdict)


def _curve_means(results: pd.DataFrame, preset: str, measure: str) -> pd.Series:
    """Per arm: the measure averaged over all query counts (per truth first).

    With oracle comparisons every arm may reach the truth before the last query, so the final
    value alone cannot show an interpolation; the height of the learning curve can.
    """
    data = results[results.preset == preset]
    return data.groupby(["arm", "truth"])[measure].mean().groupby("arm").mean()


def _sweep_claim(results: pd.DataFrame) -> Claim:
    text = (
        "As the simulated beta_f goes from 0 to inf, rich-query performance interpolates between "
        "comparison-only and oracle performance."
    )
    paper = "Fig. 5: monotone improvement from the comparison-only level to the oracle level"
    if "beta_sweep" not in set(results.preset):
        return Claim("sweep-interpolates", text, paper, "preset 'beta_sweep' not run", "not run")
    parts, ok = [], []
    for measure in ("close_mass", "p_truth"):
        means = _curve_means(results, "beta_sweep", measure)
        sweep = sorted(
            (float(a.split("=", 1)[1]), v)
            for a, v in means.items()
            if a.startswith("rich-betaf_s=")
        )
        _, values = zip(*sweep, strict=True)
        rho = spearmanr(np.arange(len(values)), values).statistic if np.ptp(values) > 0 else np.nan
        low, high = values[0], values[-1]
        comparison, oracle = means.get("comparison", np.nan), means.get("rich-oracle", np.nan)
        # "Interpolates": rises with beta_f_s, from the comparison-only level at beta_f_s = 0
        # to the oracle level at inf, each end within 10 % of the comparison-oracle gap.
        tol = 0.1 * abs(oracle - comparison)
        trend = bool(np.isfinite(rho) and rho > 0.5 and high > low)
        ends = abs(low - comparison) <= tol and high >= oracle - tol
        ok.append("yes" if trend and ends else ("partly" if trend else "no"))
        parts.append(
            f"{measure} averaged over the learning curve: comparison {comparison:.3g}, "
            f"beta_f_s=0 {low:.3g} … inf {high:.3g}, oracle {oracle:.3g}; Spearman rho "
            f"over beta_f_s {rho:.2f}"
        )
    verdict = "yes" if set(ok) == {"yes"} else ("no" if set(ok) == {"no"} else "partly")
    return Claim("sweep-interpolates", text, paper, "; ".join(parts), verdict)


def evaluate(stats: pd.DataFrame, results: pd.DataFrame) -> pd.DataFrame:
    """Every claim's verdict, one row each."""
    claims: list[Claim] = []
    oracle = {
        "p_truth": ("F(1,778) = 374.02, p < .0001", 1e-4),
        "close_mass": ("F(1,778) = 33.60, p < .0001", 1e-4),
        "map_alignment": ("F(1,778) = 4.89, p = .02", 0.05),
        "regret": ("F(1,778) = 10.14, p < .01", 0.01),
    }
    words = {
        "p_truth": "assign higher P(theta_GT)",
        "close_mass": "put more mass near theta_GT",
        "map_alignment": "give a MAP estimate better aligned with theta_GT",
        "regret": "give lower regret",
    }
    for measure, (paper, alpha) in oracle.items():
        claims.append(
            _significant_claim(
                stats,
                f"oracle-{measure}",
                f"With oracle users, rich queries {words[measure]} than comparison-only queries.",
                paper,
                "oracle",
                "comparison",
                "rich",
                measure,
                alpha,
            )
        )
    for measure in oracle:
        claims.append(
            _significant_claim(
                stats,
                f"noisy-{measure}",
                f"With noisy users, rich queries {words[measure]} than comparison-only queries.",
                "F(1,1e+5) > 335, p < .0001 for all four measures",
                "noisy",
                "comparison",
                "rich",
                measure,
                1e-4,
            )
        )
    for measure in ("p_truth", "close_mass"):
        claims.append(
            _significant_claim(
                stats,
                f"noisy-control-{measure}",
                f"Control (not in the paper): rich queries {words[measure]} than comparison-only "
                f"queries answered with the rich block's beta_c = {PILOT_BETA_C_RICH:g}, i.e. the "
                "feature answers help beyond the pilot's more accurate rich-block comparisons.",
                "not tested in the paper",
                "noisy",
                "comparison-betac=5.65",
                "rich",
                measure,
                1e-4,
            )
        )
    claims.append(
        _significant_claim(
            stats,
            "fig4-converges-faster",
            "With the Fig. 4 caption's noise, rich queries concentrate the belief near theta_GT "
            "faster than comparison-only queries.",
            "Fig. 4 scatter (qualitative)",
            "noisy_fig4",
            "comparison",
            "rich",
            "close_mass",
            0.05,
        )
    )
    claims.append(_sweep_claim(results))
    claims.append(
        _significant_claim(
            stats,
            "skip-helps",
            "Allowing users to say 'I don't know' helps: more mass near theta_GT than answering "
            "every feature query.",
            "close-theta mass 0.8 vs 0.6; P(theta_GT) 0.016 vs 0.012 after 40 queries (one truth)",
            "skip",
            "no-skip",
            "skip-allowed",
            "close_mass",
            0.05,
        )
    )
    claims.append(
        _significant_claim(
            stats,
            "skip-allowed-p-truth",
            "Allowing skips raises P(theta_GT).",
            "0.012 -> 0.016 after 40 queries (one truth)",
            "skip",
            "no-skip",
            "skip-allowed",
            "p_truth",
            0.05,
        )
    )
    modeled = _significant_claim(
        stats,
        "skip-modeling-hurts",
        "Modelling skips in the learner (skip-aware objective, eq. 10) hurts compared with "
        "allowing but not modelling them.",
        "close-theta mass 0.23 vs 0.9; P(theta_GT) 0.003 vs 0.016 (one truth)",
        "skip",
        "skip-allowed",
        "skip-modeled",
        "close_mass",
        0.05,
    )
    # The claim is that arm b (modelled) is *worse*: invert the verdict's direction.
    row = _row(stats, "skip", "skip-allowed", "skip-modeled", "close_mass")
    if row is not None:
        worse = row.mean_b < row.mean_a
        significant = np.isfinite(row.p) and row.p < 0.05
        verdict = "yes" if worse and significant else ("partly" if worse else "no")
        modeled = Claim(modeled.id, modeled.claim, modeled.paper, modeled.measured, verdict)
    claims.append(modeled)
    return pd.DataFrame([asdict(c) for c in claims])


def to_markdown(claims: pd.DataFrame) -> str:
    """A Markdown table of :func:`evaluate`'s output."""
    lines = ["| claim | paper | measured | reproduces |", "|---|---|---|---|"]
    for row in claims.itertuples():
        lines.append(f"| {row.claim} | {row.paper} | {row.measured} | **{row.reproduces}** |")
    return "\n".join(lines) + "\n"
