import json

from typer.testing import CliRunner

from richpref.cli import app

runner = CliRunner()
SMALL_JSON = {
    "num_train_envs": 3,
    "num_test_envs": 1,
    "test_starts_per_env": 2,
    "num_hypotheses": 12,
    "num_plausible": 4,
    "num_truths": 3,
    "min_plausible_fraction": 0.6,
    "scale_samples": 100,
    "optimizer": {"num_restarts": 1, "num_samples": 64, "iterations": 5},
}


def test_pool_build_info_render(tmp_path):
    config = tmp_path / "small.json"
    config.write_text(json.dumps(SMALL_JSON))
    out = tmp_path / "artifacts"
    result = runner.invoke(app, ["pool", "build", "--config", str(config), "--out", str(out)])
    assert result.exit_code == 0, result.output
    (directory,) = out.iterdir()
    assert "queries" in result.output
    again = runner.invoke(app, ["pool", "build", "--config", str(config), "--out", str(out)])
    assert again.exit_code == 0 and "up to date" in again.output
    info = runner.invoke(app, ["pool", "info", str(directory)])
    assert info.exit_code == 0 and "hypotheses" in info.output and "12" in info.output
    png = tmp_path / "q.png"
    drawn = runner.invoke(app, ["render", str(directory), "--query", "1", "--out", str(png)])
    assert drawn.exit_code == 0, drawn.output
    assert png.read_bytes()[:4] == b"\x89PNG"
    bad = runner.invoke(app, ["render", str(directory), "--query", "100000", "--out", str(png)])
    assert bad.exit_code != 0 and "queries" in bad.output


def test_bad_config_and_missing_artifact(tmp_path):
    config = tmp_path / "bad.json"
    config.write_text(json.dumps({"num_train_envs": 0}))
    result = runner.invoke(app, ["pool", "build", "--config", str(config), "--out", str(tmp_path)])
    assert result.exit_code != 0 and "num_train_envs" in result.output
    config.write_text(json.dumps({"nonsense": 1}))
    result = runner.invoke(app, ["pool", "build", "--config", str(config), "--out", str(tmp_path)])
    assert result.exit_code != 0 and "nonsense" in result.output
    config.write_text("{oops")
    result = runner.invoke(app, ["pool", "build", "--config", str(config)])
    assert result.exit_code != 0 and "JSON" in result.output
    info = runner.invoke(app, ["pool", "info", str(tmp_path / "nowhere")])
    assert info.exit_code == 1 and "not a richpref artifact" in " ".join(info.output.split())
