"""The claim records and the one judging function, on hand-built statistics (no simulation)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pandas as pd
import pytest

from richpref.experiments import claims
from richpref.experiments.presets import get_preset
from richpref.paper import MEASURES

PAPER_SCALE = Path(__file__).resolve().parents[2] / "docs" / "paper-scale"
BY_ID = {claim.id: claim for claim in claims.CLAIMS}
SWEEP = BY_ID["sweep-interpolates"]
NO_CURVES = claims.curve_means(pd.DataFrame())


def _stats(*rows: dict) -> pd.DataFrame:
    """A stats table with the columns the judge reads; unspecified values are neutral."""
    base = {"final_a": 0.0, "final_b": 0.0, "F": 1.0, "df2": 100}
    return pd.DataFrame([{**base, **row} for row in rows])


def _pair(claim, mean_a, mean_b, p, **extra) -> pd.DataFrame:
    a, b = claim.arms
    row = {"preset": claim.preset, "measure": claim.measures[0], "arm_a": a, "arm_b": b}
    return _stats({**row, "mean_a": mean_a, "mean_b": mean_b, "p": p, **extra})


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
    assert _verdict(claim, stats) == "yes"
    assert _verdict(BY_ID["noisy-p_truth"], stats) == "no"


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
    verdicts = {}
    for line in (PAPER_SCALE / "claims.md").read_text().splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        verdicts[cells[0]] = cells[3].strip("*")
    return verdicts


def test_registry_is_well_formed():
    assert len(BY_ID) == len(claims.CLAIMS), "ids are unique"
    assert len({c.statement for c in claims.CLAIMS}) == len(claims.CLAIMS)
    paper = _paper_verdicts()
    for claim in claims.CLAIMS:
        arms = {arm.name for arm in get_preset(claim.preset).arms}
        assert set(claim.arms) <= arms, claim.id
        assert claim.measures and set(claim.measures) <= set(MEASURES), claim.id
        assert claim.direction in claims.DIRECTIONS and claim.at in claims.POINTS, claim.id
        if claim.direction in ("higher", "lower"):
            assert len(claim.arms) == 2 and 0 < claim.alpha < 1, claim.id
        else:
            assert len(claim.arms) >= 3 and claim.alpha is None and claim.parameter, claim.id
        for name, value in claim.paper_values or ():
            assert isinstance(name, str) and isinstance(value, float), claim.id
        assert claim.cause is None or claim.cause in claims.CAUSES, claim.id
        assert (claim.cause is None) == (claim.shown_by is None), claim.id
        # A cause exactly for the claims that do not reproduce at paper scale.
        assert (claim.cause is None) == (paper[claim.statement] == "yes"), claim.id
    assert set(paper) == {c.statement for c in claims.CLAIMS}


def _p(text: str) -> float:
    """A p-value as :func:`format_p` wrote it, as a value inside its interval."""
    text = text.strip()
    if text == "n/a":
        return math.nan
    bounds = {"< .0001": 5e-5, "< .001": 5e-4, "< .01": 5e-3}
    return bounds[text] if text in bounds else float(text.removeprefix("= "))


def _paper_stats() -> pd.DataFrame:
    """``docs/paper-scale/stats.md`` back as a stats table."""
    rows = []
    for line in (PAPER_SCALE / "stats.md").read_text().splitlines()[2:]:
        if not line.startswith("| "):  # the note under the table
            continue
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        preset, measure, a, b, ma, mb, fa, fb, mixed, per_run = cells[:10]  # then RM ANOVA
        test = re.compile(r"F\(1,(\d+)\) = ([\d.na/]+), p (.+)")
        df2, f, p = test.fullmatch(mixed).groups()
        runs = test.fullmatch(per_run)
        df_runs, f_runs, p_runs = runs.groups() if runs else ("0", "nan", "n/a")
        rows.append(
            {"preset": preset, "measure": measure, "arm_a": a, "arm_b": b, "mean_a": float(ma)}
            | {"mean_b": float(mb), "final_a": float(fa), "final_b": float(fb)}
            | {"F": float(f), "df2": int(df2), "p": _p(p)}
            | {"F_runs": float(f_runs), "df_runs": int(df_runs), "p_runs": _p(p_runs)}
        )
    return pd.DataFrame(rows)


def test_paper_scale_verdicts_are_the_committed_ones():
    """The committed paper-scale statistics, judged again, give the committed claims."""
    stats = _paper_stats()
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
    lines = (PAPER_SCALE / "claims.md").read_text().splitlines()[2:]
    measured = {c.strip("| ").split(" | ")[0]: c.split(" | ")[2] for c in lines}
    for claim in claims.CLAIMS:
        verdict = claims.judge(claim, stats, curves)
        assert verdict.reproduces == paper[claim.statement], claim.id
        if claim.direction in ("higher", "lower"):
            assert verdict.measured == measured[claim.statement], claim.id


def test_markdown_has_cause_and_shown_by():
    claim = BY_ID["noisy-regret"]
    table = pd.DataFrame(
        [dataclasses.asdict(claims.judge(claim, _pair(claim, 0.5, 0.7, 1e-5), NO_CURVES))]
    )
    text = claims.to_markdown(table)
    assert text.splitlines()[0] == "| claim | paper | measured | reproduces | cause | shown by |"
    assert "**no** | method property | richpref simulate noisy" in text
    columns = ["id", "claim", "paper", "measured", "reproduces", "cause", "shown_by"]
    assert list(table.columns) == columns


def test_measured_text_shows_the_per_run_test_and_where_it_disagrees():
    claim = BY_ID["noisy-p_truth"]
    both = _pair(claim, 0.1, 0.2, 1e-5, F_runs=30.0, df_runs=3998, p_runs=1e-6)
    text = claims.judge(claim, both, NO_CURVES).measured
    assert "per run F(1,3998) = 30.00, p < .0001" in text and "only" not in text
    rows_only = _pair(claim, 0.1, 0.2, 1e-5, F_runs=2.0, df_runs=3998, p_runs=0.2)
    judged = claims.judge(claim, rows_only, NO_CURVES)
    assert judged.reproduces == "yes"  # the verdict uses the paper's (rows) test
    assert judged.measured.endswith("(significant at 0.0001 under the rows model only)")
    runs_only = _pair(claim, 0.1, 0.2, 0.01, F_runs=40.0, df_runs=3998, p_runs=1e-6)
    judged = claims.judge(claim, runs_only, NO_CURVES)
    assert judged.reproduces == "partly"
    assert judged.measured.endswith("under the per-run model only)")
    wrong_way = _pair(claim, 0.2, 0.1, 1e-5, F_runs=2.0, df_runs=3998, p_runs=0.2)
    assert "only" not in claims.judge(claim, wrong_way, NO_CURVES).measured
