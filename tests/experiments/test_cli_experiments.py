import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from richpref.cli import app

from .conftest import small_quick_presets

runner = CliRunner()
TINY_JSON = {
    "num_train_envs": 8,
    "num_test_envs": 1,
    "test_starts_per_env": 2,
    "num_hypotheses": 40,
    "num_plausible": 8,
    "num_truths": 6,
    "min_plausible_fraction": 0.6,
    "scale_samples": 100,
    "optimizer": {"num_restarts": 1, "num_samples": 64, "iterations": 5},
}


@pytest.mark.slow
def test_reproduce_quick_writes_everything_and_resumes(quick_run, monkeypatch):
    assert quick_run.exit_code == 0, quick_run.output
    assert "reproduce (quick) finished" in quick_run.output
    out, arts = quick_run.out, quick_run.artifacts
    for name in ("report.md", "stats.csv", "stats.md", "claims.csv", "claims.md", "manifest.json"):
        assert (out / name).exists(), name
    # the domain and its draw 1 for the *_domains presets (Scale.domains = 2 here)
    assert quick_run.draws == 2
    assert len(list(arts.glob("driving-*"))) == quick_run.draws
    assert not (out / "artifacts").exists()
    claims = pd.read_csv(out / "claims.csv")
    # every claim is judged but those on presets `reproduce` leaves to the paper scale
    from richpref.experiments.claims import CLAIMS
    from richpref.experiments.presets import PRESETS

    later = {c.statement for c in CLAIMS if "quick" not in PRESETS[c.preset].reproduce}
    assert later  # skip_factorial_704's claims
    assert set(claims.claim[claims.reproduces == "not run"]) == later
    small_quick_presets(monkeypatch)  # the same tasks as the run's
    again = runner.invoke(app, ["simulate", "noisy", "--scale", "quick", *quick_run.args])
    assert again.exit_code == 0 and "0 tasks computed" in again.output  # resumed: nothing to do


def test_bad_arguments(tmp_path):
    result = runner.invoke(app, ["simulate", "nope"])
    assert result.exit_code != 0 and "oracle" in result.output
    result = runner.invoke(app, ["simulate", "noisy", "--scale", "huge"])
    assert result.exit_code != 0 and "quick" in result.output
    result = runner.invoke(app, ["simulate", "noisy", "--executor", "cloud"])
    assert result.exit_code != 0 and "dask" in result.output
    result = runner.invoke(app, ["analyze", str(tmp_path)])
    assert result.exit_code == 1 and "no results" in " ".join(result.output.split())


def test_reproduce_runs_the_presets_of_its_scale(tmp_path, monkeypatch):
    # The synthesis presets run in `reproduce --scale quick` only; at paper scale they are
    # named as not run (simulate runs them), and every other preset runs.
    import richpref.cli.experiments as cli
    from richpref.experiments.presets import PRESETS

    ran = []
    monkeypatch.setattr(cli, "_simulate_one", lambda name, *args: ran.append(name))
    monkeypatch.setattr(cli, "analyze", lambda out: None)
    for scale in ("quick", "paper"):
        ran.clear()
        result = runner.invoke(app, ["reproduce", "--scale", scale, "--out", str(tmp_path / scale)])
        assert result.exit_code == 0, result.output
        expected = [name for name, preset in PRESETS.items() if scale in preset.reproduce]
        assert ran == expected
    assert {"synthesis_oracle", "synthesis_noisy"} <= set(PRESETS) - set(ran)
    assert "synthesis_oracle" in " ".join(result.output.split())


def test_a_scale_too_big_for_the_domain_is_refused_before_any_work(quick_run, tmp_path):
    from tests.conftest import one_line_error

    config = quick_run.args[quick_run.args.index("--domain") + 1]  # the small domain: 5 truths
    empty = tmp_path / "no-artifacts"
    args = ["simulate", "noisy", "--domain", config, "--out", str(tmp_path / "runs")]
    refused = runner.invoke(app, [*args, "--artifacts", str(empty)])
    one_line_error(refused, "asks for 6 ground truths", "config has 5", "--truths 5")
    assert not empty.exists()  # refused before building anything
    smaller = ["--truths", "2", "--seeds", "1", "--queries", "4", "--executor", "inline"]
    result = runner.invoke(app, [*args, "--artifacts", str(quick_run.artifacts), *smaller])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "runs" / "manifest.json").read_text())["preset:noisy"]
    assert (manifest["num_truths"], manifest["seeds_per_truth"], manifest["num_queries"]) == (
        2,
        1,
        4,
    )
    rows = pd.read_parquet(next((tmp_path / "runs" / "results" / "noisy").glob("*.parquet")))
    assert rows["step"].max() == 4
