"""The claim records and the one judging function, on hand-built statistics (no simulation)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pandas as pd
import pytest

from richpref.experiments import claims, statistics
from richpref.experiments.diagnostics import QUERY_MEASURES
from richpref.experiments.presets import get_preset
from richpref.paper import MEASURES

PAPER_SCALE = Path(__file__).resolve().parents[2] / "docs" / "paper-scale"
BY_ID = {claim.id: claim for claim in claims.CLAIMS}
SWEEP = BY_ID["sweep-interpolates"]
NO_CURVES = claims.curve_means(pd.DataFrame())


def _stats(*rows: dict) -> pd.DataFrame:
    """A stats table with the columns the judge reads; unspecified values are neutral."""
    base = {"final_a": 0.0, "final_b": 0.0, "F": 1.0, "df2": 100, "p": 0.5, "unit": "truth"}
    return pd.DataFrame([{**base, **row} for row in rows])


def _pair(claim, mean_a, mean_b, p, units=20, paper_p=0.5, **extra) -> pd.DataFrame:
    """One stats row whose judge (truth-level) test has p-value ``p``, the paper's ``paper_p``."""
    a, b = claim.arms
    row = {"preset": claim.preset, "measure": claim.measures[0], "arm_a": a, "arm_b": b}
    judge = {
        "effect_units": mean_b - mean_a,
        "F_units": 10.0 if math.isfinite(p) else math.nan,
        "p_units": p,
        "units": units,
        "df_units": units - 1,
        "wins_units": units if mean_b > mean_a else 0,
        "below_units": units if mean_b < mean_a else 0,
        "mde_units": 0.01,
    }
    return _stats({**row, "mean_a": mean_a, "mean_b": mean_b, "p": paper_p, **judge, **extra})


def _verdict(claim, stats=None, curves=None) -> str:
    stats = _stats() if stats is None else stats
    return claims.judge(claim, stats, NO_CURVES if curves is None else curves).reproduces


@pytest.mark.parametrize(
    ("mean_a", "mean_b", "p", "expected"),
    [
        (0.1, 0.2, 1e-5, "yes"),  # higher and significant at the paper's p < .0001
        (0.1, 0.2, 1e-3, "partly"),  # right direction, not significant at alpha
        (0.1, 0.2, math.nan, "partly"),  # no test (degenerate data): direction only
        (0.2, 0.1, 1e-5, "no"),  # significant, the other way
        (0.2, 0.2, 1e-5, "no"),  # no difference
    ],
)
def test_higher_claim_verdicts(mean_a, mean_b, p, expected):
    claim = BY_ID["noisy-p_truth"]
    assert claim.direction == "higher" and claim.alpha == 1e-4
    assert _verdict(claim, _pair(claim, mean_a, mean_b, p)) == expected


@pytest.mark.parametrize(
    ("mean_a", "mean_b", "p", "expected"),
    [(0.7, 0.5, 1e-5, "yes"), (0.7, 0.5, 0.3, "partly"), (0.5, 0.7, 1e-5, "no")],
)
def test_lower_claims_regret_and_skip_modeling(mean_a, mean_b, p, expected):
    for cid in ("noisy-regret", "skip-modeling-hurts"):
        claim = BY_ID[cid]
        assert claim.direction == "lower"
        assert _verdict(claim, _pair(claim, mean_a, mean_b, p)) == expected, cid


def test_alpha_is_the_papers_per_claim():
    claim = BY_ID["oracle-map_alignment"]  # paper: p = .02, judged at .05
    assert _verdict(claim, _pair(claim, 0.9, 0.95, 0.03)) == "yes"
    claim = BY_ID["oracle-regret"]  # paper: p < .01
    assert _verdict(claim, _pair(claim, 0.3, 0.2, 0.03)) == "partly"


def test_final_point_uses_the_last_query():
    claim = dataclasses.replace(BY_ID["noisy-p_truth"], at="final")
    stats = _pair(claim, 0.2, 0.1, 1e-5, final_a=0.1, final_b=0.3)
    stats["effect_units_final"], stats["F_units_final"], stats["p_units_final"] = 0.2, 40.0, 1e-5
    assert _verdict(claim, stats) == "yes"
    assert _verdict(BY_ID["noisy-p_truth"], stats) == "no"


def test_the_judge_is_the_truth_level_test_not_the_papers():
    claim = BY_ID["noisy-p_truth"]
    rows_only = claims.judge(claim, _pair(claim, 0.1, 0.2, 0.3, paper_p=1e-9), NO_CURVES)
    assert rows_only.reproduces == "partly"  # the paper's test alone cannot make it a yes
    assert rows_only.cause == "insufficient evidence"
    assert "p = .30" in rows_only.measured
    assert "the paper's test (mixed model over rows)" in rows_only.measured
    assert rows_only.paper_test_p == 1e-9 and rows_only.p == 0.3
    truth_only = claims.judge(claim, _pair(claim, 0.1, 0.2, 1e-6, paper_p=0.4), NO_CURVES)
    assert truth_only.reproduces == "yes" and truth_only.cause == ""
    # The judge's direction is the mean over truths, not the rows' means.
    mixed = _pair(claim, 0.1, 0.2, 1e-6, effect_units=-0.05)
    assert _verdict(claim, mixed) == "no"


@pytest.mark.parametrize(
    ("p", "alpha", "verdict", "at_05"),
    [(0.01, 1e-4, "partly", "yes"), (0.2, 1e-4, "partly", "no"), (1e-5, 1e-4, "yes", "yes")],
)
def test_alpha_and_the_conventional_level_are_both_reported(p, alpha, verdict, at_05):
    claim = BY_ID["noisy-close_mass"]
    assert claim.alpha == alpha
    judged = claims.judge(claim, _pair(claim, 0.1, 0.2, p), NO_CURVES)
    assert (judged.reproduces, judged.holds_at_05) == (verdict, at_05)
    assert judged.alpha == alpha and judged.alpha_source == "the paper's reported level"
    wrong = claims.judge(claim, _pair(claim, 0.2, 0.1, 1e-9), NO_CURVES)
    assert (wrong.reproduces, wrong.holds_at_05) == ("no", "no")


def test_identical_streams_are_not_testable():
    claim = BY_ID["noisy-close_mass"]
    judged = claims.judge(
        claim, _pair(claim, 0.1, 0.2, 1e-9, paper_p=1e-9, identical_streams=True), NO_CURVES
    )
    assert judged.reproduces == "not testable" and judged.cause == "not testable"
    assert "same queries and got the same answers" in judged.shown_by
    assert judged.holds_at_05 == "n/a"


def test_a_skip_claim_without_skips_is_not_testable():
    claim = BY_ID["authors-skip-helps"]
    assert claim.needs_skips
    none = _pair(claim, 0.1, 0.2, 1e-9, skips_b=0, answers_b=16000)
    judged = claims.judge(claim, none, NO_CURVES)
    assert judged.reproduces == "not testable"
    assert "skipped no feature answer (0 of 16000)" in judged.shown_by
    some = _pair(claim, 0.1, 0.2, 1e-9, skips_b=3, answers_b=16000)
    assert _verdict(claim, some) == "yes"
    # A claim that is not about skipping is judged whatever the skips.
    assert (
        _verdict(BY_ID["noisy-close_mass"], _pair(BY_ID["noisy-close_mass"], 0.1, 0.2, 1e-9))
        == "yes"
    )


def test_every_verdict_but_yes_has_a_cause():
    claim = BY_ID["fig4-converges-faster"]  # no record cause
    assert claim.cause is None
    for stats, expected in [
        (_pair(claim, 0.1, 0.2, 0.3), ("partly", "insufficient evidence")),
        (_pair(claim, 0.2, 0.1, 0.3), ("no", "undetermined")),
        (_pair(claim, 0.1, 0.2, 1e-3), ("yes", "")),
    ]:
        judged = claims.judge(claim, stats, NO_CURVES)
        assert (judged.reproduces, judged.cause) == expected
        assert bool(judged.shown_by) == bool(judged.cause)
        assert judged.cause == "" or judged.cause in claims.JUDGED_CAUSES


def test_missing_arm_or_preset_is_not_run():
    claim = BY_ID["noisy-close_mass"]
    other = _stats(
        {"preset": "noisy", "measure": "close_mass", "arm_a": "comparison"}
        | {"arm_b": "rich-signed", "mean_a": 0.1, "mean_b": 0.2, "p": 1e-5}
    )
    verdict = claims.judge(claim, other, NO_CURVES)
    assert verdict.reproduces == "not run"
    assert "not run" in verdict.measured and verdict.cause == ""
    table = claims.evaluate(_stats(), pd.DataFrame())
    assert set(table.reproduces) == {"not run"}
    assert table.loc[0, "measured"] == "preset 'oracle' not run"


def test_cause_and_shown_by_only_when_not_reproduced():
    claim = BY_ID["noisy-regret"]
    failed = claims.judge(claim, _pair(claim, 0.5, 0.7, 1e-5), NO_CURVES)
    assert (failed.cause, failed.shown_by) == (claim.cause, claim.shown_by)
    passed = claims.judge(claim, _pair(claim, 0.7, 0.5, 1e-5), NO_CURVES)
    assert (passed.cause, passed.shown_by) == ("", "")


def _curves(levels: dict[str, dict[str, float]], preset: str = "beta_sweep") -> pd.DataFrame:
    rows = [
        {"preset": preset, "arm": arm, "measure": measure, "value": value}
        for measure, arms in levels.items()
        for arm, value in arms.items()
    ]
    return pd.DataFrame(rows)


def _sweep_levels(low: float, high: float, lower=0.5, upper=0.9, reverse=False) -> dict:
    sweep = SWEEP.arms[1:-1]
    steps = [low + (high - low) * i / (len(sweep) - 1) for i in range(len(sweep))]
    steps = steps[::-1] if reverse else steps
    return {SWEEP.arms[0]: lower, **dict(zip(sweep, steps, strict=True)), SWEEP.arms[-1]: upper}


@pytest.mark.parametrize(
    ("close_mass", "p_truth", "expected"),
    [
        (_sweep_levels(0.5, 0.9), _sweep_levels(0.5, 0.9), "yes"),  # comparison -> oracle
        (_sweep_levels(0.52, 0.88), _sweep_levels(0.5, 0.9), "yes"),  # ends within 10 %
        (_sweep_levels(0.5, 0.6), _sweep_levels(0.5, 0.6), "partly"),  # short of the oracle
        (_sweep_levels(0.5, 0.9), _sweep_levels(0.5, 0.9, reverse=True), "partly"),  # one of two
        (_sweep_levels(0.5, 0.9, reverse=True), _sweep_levels(0.5, 0.5), "no"),  # none rises
    ],
)
def test_between_claim_verdicts(close_mass, p_truth, expected):
    curves = _curves({"close_mass": close_mass, "p_truth": p_truth})
    assert _verdict(SWEEP, curves=curves) == expected


def test_increasing_claim_and_a_missing_sweep_arm():
    rising = claims.PaperClaim(
        "sweep-rises",
        "Rises with beta_f_s.",
        "Fig. 5",
        "beta_sweep",
        SWEEP.arms[1:-1],
        ("close_mass",),
        "increasing",
        parameter="beta_f_s",
    )
    up, down = _sweep_levels(0.5, 0.6), _sweep_levels(0.5, 0.6, reverse=True)
    assert _verdict(rising, curves=_curves({"close_mass": up})) == "yes"
    assert _verdict(rising, curves=_curves({"close_mass": down})) == "no"
    del up["rich-betaf_s=inf"]
    assert _verdict(SWEEP, curves=_curves({"close_mass": up, "p_truth": up})) == "not run"


def test_curve_means_average_per_truth_first():
    results = pd.DataFrame(
        {
            "preset": "beta_sweep",
            "arm": "comparison",
            "truth": [0, 0, 0, 1],
            "close_mass": [0.0, 0.0, 0.0, 1.0],
        }
    )
    curves = claims.curve_means(results)
    assert curves.set_index("measure").loc["close_mass", "value"] == pytest.approx(0.5)


def _paper_verdicts() -> dict[str, str]:
    """``docs/paper-scale/claims.md``: claim statement -> committed verdict."""
    lines = (PAPER_SCALE / "claims.md").read_text().splitlines()
    table = [line for line in lines if line.startswith("| ")]
    split = lambda line: [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]  # noqa: E731
    header = split(table[0])
    column = header.index("reproduces")
    verdicts = {}
    for line in table[1:]:
        cells = split(line)
        verdicts[cells[0].replace("\\|", "|")] = cells[column].split("**")[1]
    return verdicts


def test_registry_is_well_formed():
    assert len(BY_ID) == len(claims.CLAIMS), "ids are unique"
    assert len({c.statement for c in claims.CLAIMS}) == len(claims.CLAIMS)
    paper = _paper_verdicts()
    for claim in claims.CLAIMS:
        arms = {arm.name for arm in get_preset(claim.preset).arms}
        assert set(claim.arms) <= arms, claim.id
        known = {*MEASURES, *QUERY_MEASURES}
        assert claim.measures and set(claim.measures) <= known, claim.id
        assert claim.direction in claims.DIRECTIONS and claim.at in claims.POINTS, claim.id
        if claim.direction in ("higher", "lower", "equivalent"):
            assert len(claim.arms) == 2 and 0 < claim.alpha < 1, claim.id
            assert (claim.direction == "equivalent") == (claim.margin_arms is not None)
            assert set(claim.margin_arms or ()) <= arms, claim.id
        else:
            assert len(claim.arms) >= 3 and claim.alpha is None and claim.parameter, claim.id
        for name, value in claim.paper_values or ():
            assert isinstance(name, str) and isinstance(value, float), claim.id
        assert claim.cause is None or claim.cause in claims.CAUSES, claim.id
        assert (claim.cause is None) == (claim.shown_by is None), claim.id
        # A record's cause only for claims that do not reproduce at paper scale (the judge
        # finds "insufficient evidence" and "not testable" itself).
        if claim.cause is not None:
            assert paper[claim.statement] != "yes", claim.id
    assert set(paper) == {c.statement for c in claims.CLAIMS}


def test_paper_scale_verdicts_are_the_committed_ones():
    """The committed paper-scale statistics, judged again, give the committed claims."""
    stats = statistics.from_markdown((PAPER_SCALE / "stats.md").read_text())
    # Balanced design: each arm's row mean is its curve average per truth first.
    sweep = stats[stats.preset.str.endswith("beta_sweep")]  # ours and the authors' reading
    curves = pd.concat(
        [
            sweep[["preset", "arm_a", "measure", "mean_a"]].set_axis(
                ["preset", "arm", "measure", "value"], axis=1
            ),
            sweep[["preset", "arm_b", "measure", "mean_b"]].set_axis(
                ["preset", "arm", "measure", "value"], axis=1
            ),
        ]
    ).drop_duplicates(["preset", "arm", "measure"])
    paper = _paper_verdicts()
    for claim in claims.CLAIMS:
        verdict = claims.judge(claim, stats, curves)
        if paper[claim.statement] == "not testable":  # skips are in the report, not stats.md
            continue
        assert verdict.reproduces == paper[claim.statement], claim.id


def test_markdown_has_cause_and_shown_by():
    claim = BY_ID["noisy-regret"]
    table = pd.DataFrame(
        [dataclasses.asdict(claims.judge(claim, _pair(claim, 0.5, 0.7, 1e-5), NO_CURVES))]
    )
    text = claims.to_markdown(table)
    header = "| claim | paper | measured | alpha | reproduces | at .05 | cause | shown by |"
    assert text.splitlines()[0] == header
    assert "| 0.0001 | **no** | no | method property | richpref simulate noisy" in text
    columns = ["id", "claim", "paper", "measured", "reproduces", "cause", "shown_by"]
    assert list(table.columns[:7]) == columns
    assert {"alpha", "alpha_source", "holds_at_05", "units", "p", "paper_test_p"} <= set(
        table.columns
    )


def test_measured_text_labels_the_judge_and_the_papers_test():
    claim = BY_ID["noisy-p_truth"]
    stats = _pair(claim, 0.1, 0.2, 1e-6, paper_p=1e-9, F_runs=30.0, df_runs=3998, p_runs=1e-6)
    text = claims.judge(claim, stats, NO_CURVES).measured
    assert text.index("judge (truth level)") < text.index("the paper's test")
    assert "F(1,19) = 10.00, p < .0001, the claimed way on 20/20 truths" in text
    assert "per-run model F(1,3998) = 30.00, p < .0001" in text
    assert "detectable at .05 with 80 % power: abs(effect) >= 0.01" in text


def test_markdown_cells_cannot_be_split_by_a_bar():
    claim = BY_ID["skip-evidence-helps"]
    assert "|" in claim.paper  # "P(c | theta)"
    table = pd.DataFrame(
        [
            dataclasses.asdict(
                claims.judge(claim, _pair(claim, 0.1, 0.2, 0.01, skips_b=3, answers_b=9), NO_CURVES)
            )
        ]
    )
    row = claims.to_markdown(table).splitlines()[2]
    assert len(re.split(r"(?<!\\)\|", row)) == 10  # 8 cells between 9 bars


def test_replicated_claims_are_judged_at_05_on_their_domain_draws():
    replicated = [c for c in claims.CLAIMS if c.id.endswith("-domains")]
    assert {c.preset for c in replicated} == {
        "oracle_domains", "noisy_domains", "noisy_fig4_domains", "skip_domains"
    }  # fmt: skip
    for claim in replicated:
        base = BY_ID[claim.id.removesuffix("-domains")]
        assert claim.arms == base.arms and claim.direction == base.direction
        assert claim.alpha == max(base.alpha, 0.05) and claim.cause is None


def test_a_single_truth_claim_is_judged_over_its_runs():
    assert BY_ID["skip-modeling-hurts-704"].needs_skips
    claim = BY_ID["skip-evidence-epsilon-mismatch-hurts-704"]
    assert claim.preset == "skip_factorial_704"
    stats = _pair(claim, 0.4, 0.2, 1e-3, units=100, unit="run")
    verdict = claims.judge(claim, stats, NO_CURVES)
    assert verdict.reproduces == "yes"
    assert "judge (over 100 runs of one truth)" in verdict.measured
    assert "the claimed way on 100/100 runs" in verdict.measured


def test_equivalence_interval_is_the_t_interval_of_the_differences():
    """Brute force: the 90 % interval computed from the per-truth differences themselves."""
    import numpy as np
    from scipy.stats import t as t_dist

    from .test_statistics import truth_interaction_runs

    table = truth_interaction_runs(effect=0.01, seed=2)
    test = statistics.truth_test(table, "close_mass", "comparison", "rich")
    means = table.groupby(["truth", "arm"])["close_mass"].mean().unstack()
    d = (means["rich"] - means["comparison"]).to_numpy()
    half = t_dist.isf(0.05, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    lo, hi = claims.equivalence_interval(test["effect"], test["F"], test["units"], 0.05)
    assert (lo, hi) == pytest.approx((d.mean() - half, d.mean() + half), rel=1e-9)
    assert all(math.isnan(v) for v in claims.equivalence_interval(0.0, 0.0, 6, 0.05))
    assert claims.equivalence_interval(0.1, math.inf, 6, 0.05) == (0.1, 0.1)


def _equivalence_stats(claim, effect, f_value, gain, units=20):
    a, b = claim.arms
    low, high = claim.margin_arms
    rows = []
    for measure in claim.measures:
        base = {"preset": claim.preset, "measure": measure, "units": units, "p_units": 0.5}
        rows.append(
            {**base, "arm_a": a, "arm_b": b, "mean_a": 0.3, "mean_b": 0.3 + effect}
            | {"effect_units": effect, "F_units": f_value}
        )
        rows.append(
            {**base, "arm_a": low, "arm_b": high, "mean_a": 0.1, "mean_b": 0.1 + gain}
            | {"effect_units": gain, "F_units": 50.0}
        )
    return _stats(*rows)


@pytest.mark.parametrize(
    ("effect", "f_value", "gain", "expected"),
    [
        (0.01, 1.0, 1.0, "yes"),  # se 0.01: interval about [-0.007, 0.027], margin 0.1
        (-0.02, 0.04, 1.0, "partly"),  # se 0.1: the estimate inside, the interval not
        (0.12, 30.0, 1.0, "no"),  # past the margin, however precisely
        (0.01, 1.0, 0.0, "no"),  # no gain: no margin to be inside
    ],
)
def test_equivalence_verdicts(effect, f_value, gain, expected):
    claim = BY_ID["skip-modeled-like-comparison"]
    assert claim.direction == "equivalent" and claim.margin_arms == ("comparison", "no-skip")
    verdict = claims.judge(claim, _equivalence_stats(claim, effect, f_value, gain), NO_CURVES)
    assert verdict.reproduces == expected
    assert "two one-sided tests over 20 truths" in verdict.measured
    if expected == "partly":
        assert verdict.cause == "insufficient evidence"
    # without the gain's row there is no margin: not run
    stats = _equivalence_stats(claim, effect, f_value, gain)
    alone = stats[stats.arm_b != "no-skip"]
    assert claims.judge(claim, alone, NO_CURVES).reproduces == "not run"


@pytest.mark.parametrize(
    ("effects", "reading"),
    [
        ((0.10, 0.11, 0.10), "holds across domains"),
        ((0.30, 0.05, 0.15), "holds on each draw alone (d0, d1, d2)"),
        ((0.20, 0.0, 0.0), "holds on some domains (d0)"),
        ((0.0, 0.0, 0.0), "no effect shown"),
    ],
)
def test_per_domain_readings(effects, reading):
    from .test_statistics import truth_interaction_runs

    claim = dataclasses.replace(BY_ID["noisy-close_mass"], alpha=0.05)
    results = pd.concat(
        [
            truth_interaction_runs(effect=e, interaction_sd=0.005, seed=40 + k).assign(domain=k)
            for k, e in enumerate(effects)
        ],
        ignore_index=True,
    )
    across, cells = claims.per_domain(claim, results)
    assert across.startswith(reading)
    assert cells.count("d") >= 3 and "effects' sd over draws" in cells
