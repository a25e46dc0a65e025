import numpy as np
import pandas as pd
import pytest

from richpref.experiments import diagnostics, statistics
from richpref.experiments.presets import PRESETS
from richpref.experiments.report import Analysis
from richpref.experiments.storage import ResultStore


@pytest.fixture(scope="module")
def analyzed(quick_run):
    """What the suite's ``reproduce --scale quick`` wrote (:func:`conftest.quick_run`)."""
    assert quick_run.exit_code == 0, quick_run.output
    out = quick_run.out
    figures = sorted((out / "figures").glob("*.png"))
    return out, Analysis(out / "report.md", out / "stats.csv", out / "claims.csv", figures)


@pytest.mark.slow
def test_analysis_writes_everything(analyzed):
    out, analysis = analyzed
    report = analysis.report.read_text()
    assert "## Claims" in report and "## noisy" in report and "## beta_sweep" in report
    assert "skipped" in report and "skip-allowed" in report
    for figure in analysis.figures:
        assert figure.exists() and figure.with_suffix(".pdf").exists()
        assert f"]({figure.relative_to(out).as_posix()})" in report
    names = {f.stem for f in analysis.figures}
    assert {"oracle_measures", "noisy_scatter", "beta_sweep_sweep", "skip_measures"} <= names
    stats = pd.read_csv(analysis.stats_csv)
    # the four measures, and the asked queries' shape (the manifest names the artifact)
    assert set(stats.measure) == set(statistics.MEASURES) | set(diagnostics.QUERY_MEASURES)
    assert {("comparison", "rich"), ("no-skip", "skip-allowed")} <= set(
        zip(stats.arm_a, stats.arm_b, strict=True)
    )
    claims = pd.read_csv(analysis.claims_csv)
    assert len(claims) >= 12
    assert set(claims.reproduces) <= {"yes", "no", "partly", "not run", "not testable"}
    # every claim runs but those on presets `reproduce` leaves to the paper scale
    from richpref.experiments.claims import CLAIMS

    later = {c.id for c in CLAIMS if "quick" not in PRESETS[c.preset].reproduce}
    assert set(claims.loc[claims.reproduces == "not run", "id"]) == later
    # every verdict but yes has a cause; alpha and the .05 reading are columns
    judged = ~claims.reproduces.isin(["yes", "not run"])
    assert (claims.loc[judged, "cause"].fillna("") != "").all()
    assert {"alpha", "holds_at_05", "units", "paper_test_p"} <= set(claims.columns)
    assert "What these results can decide" in report
    assert "What the online learner believes about beta" in report
    online = ResultStore(out).read("beta_online")
    assert online.loc[online.arm == "user-1x-online", "beta_posterior_1x"].notna().all()


def test_mixed_model_detects_a_real_effect_and_not_a_null_one():
    rng = np.random.default_rng(0)
    rows = []
    for truth in range(8):
        offset = rng.normal()
        for arm, shift in (("comparison", 0.0), ("rich", 0.5)):
            for seed in range(5):
                for step in range(6):
                    value = offset + shift + 0.1 * step + rng.normal(scale=0.3)
                    rows.append((truth, arm, seed, step, value))
    table = pd.DataFrame(rows, columns=["truth", "arm", "seed", "step", "close_mass"])
    table["preset"] = "synthetic"
    real = statistics.compare(table, "close_mass", "comparison", "rich")
    assert real.effect == pytest.approx(0.5, abs=0.05)
    assert real.p < 1e-6 and real.b_better
    assert real.anova_p < 1e-3 and real.anova_df1 == 1 and real.anova_df2 == 7
    null = table.copy()
    null.loc[null.arm == "rich", "close_mass"] -= 0.5
    none = statistics.compare(null, "close_mass", "comparison", "rich")
    assert none.p > 0.01


def test_format_p():
    assert statistics.format_p(1e-6) == "< .0001"
    assert statistics.format_p(0.02) == "= .02"
    assert statistics.format_p(float("nan")) == "n/a"


def test_reproduce_on_an_artifact_runs_what_that_domain_can():
    """A built artifact is one domain: presets of several draws are left out on any, and on
    another domain than driving, those of its simulator, its authors' code or its weights."""
    runs = {
        kind: {n for n, p in PRESETS.items() if p.not_on_artifact("quick", kind) is None}
        for kind in ("driving", "generic")
    }
    drawn = {n for n in PRESETS if n.endswith("_domains")}
    assert drawn and runs["driving"] == set(PRESETS) - drawn
    needs_driving = {n for n in PRESETS if n.startswith(("authors_", "synthesis_"))}
    assert runs["generic"] == set(PRESETS) - drawn - needs_driving - {"skip_factorial_704"}
    assert {"oracle", "noisy", "skip", "beta_online", "off_grid"} <= runs["generic"]
    reason = PRESETS["synthesis_noisy"].not_on_artifact("quick", "generic")
    assert "driving simulator" in reason


def test_claims_are_judged_on_the_presets_of_the_paper_domain_only(tmp_path):
    from richpref.experiments.report import PAPER_KIND, preset_kinds

    artifact = tmp_path / "gone"
    manifest = {
        "preset:oracle": {"domain_kind": "generic", "artifact": str(artifact)},
        "preset:noisy": {"domain_kind": "driving"},
        "preset:skip": {"artifact": str(artifact)},  # written before the kind was recorded
    }
    kinds = preset_kinds(manifest, ["oracle", "noisy", "skip", "beta_sweep"])
    assert kinds == {
        "oracle": "generic",
        "noisy": PAPER_KIND,
        "skip": PAPER_KIND,
        "beta_sweep": PAPER_KIND,
    }
