import json
from pathlib import Path

import pytest
from tests.conftest import one_line_error
from typer.testing import CliRunner

from richpref.cli import app
from richpref.driving import artifact
from richpref.driving.world import FEATURE_NAMES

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


@pytest.mark.slow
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


@pytest.fixture(scope="module")
def small_artifact(small_domain, tmp_path_factory):
    return artifact.save(small_domain, tmp_path_factory.mktemp("cli") / "small")


def test_pool_info_names_each_scale_and_the_versions(small_artifact, tmp_path):
    info = runner.invoke(app, ["pool", "info", str(small_artifact)])
    assert info.exit_code == 0, info.output
    lines = info.output.splitlines()
    for name, scale in zip(FEATURE_NAMES, artifact.load(small_artifact).scale, strict=True):
        (row,) = [line for line in lines if f"scale of {name} " in line]
        assert f"{scale:.4g}" in row
    versions = artifact.read_manifest(small_artifact)["versions"]
    assert set(versions) == {"richpref", "numpy", "jax", "python"}
    for name, version in versions.items():
        (row,) = [line for line in lines if f"built with {name} " in line]
        assert version in row and "installed" not in row  # built with what is installed

    other = tmp_path / "other"
    other.mkdir()
    (other / artifact.ARRAYS).write_bytes((small_artifact / artifact.ARRAYS).read_bytes())
    manifest = artifact.read_manifest(small_artifact)
    manifest["versions"]["numpy"] = "1.0.0"
    (other / artifact.MANIFEST).write_text(json.dumps(manifest))
    info = runner.invoke(app, ["pool", "info", str(other)])
    assert info.exit_code == 0, info.output
    (row,) = [line for line in info.output.splitlines() if "built with numpy" in line]
    assert "1.0.0 (installed: " in row


def test_unwritable_outputs_are_one_line(small_artifact, tmp_path):
    (tmp_path / "file").write_text("")
    (tmp_path / "folder.png").mkdir()
    cases = [
        (tmp_path / "missing" / "q.png", ("--out", "missing", "does not exist")),
        (Path("/nonexistent/dir/q.png"), ("/nonexistent/dir", "does not exist; create it first")),
        (tmp_path / "file" / "q.gif", ("--out", "file", "is a file")),
        (tmp_path / "folder.png", ("folder.png is a folder",)),
    ]
    for out, words in cases:
        result = runner.invoke(app, ["render", str(small_artifact), "--out", str(out)])
        one_line_error(result, *words)
    assert not (tmp_path / "missing").exists()
    result = runner.invoke(app, ["pool", "build", "--out", str(tmp_path / "file" / "artifacts")])
    one_line_error(result, "--out", "cannot make the folder", "is a file")


@pytest.mark.parametrize(
    ("config", "words"),
    [
        ({"seed": "x"}, ("--config", "bad.json", "seed must be an integer", '"x"')),
        ({"num_train_envs": True}, ("num_train_envs must be an integer", "true")),
        ({"world": {"dt": "fast"}}, ("world.dt must be a number",)),
        ({"optimizer": {"iterations": 2.5}}, ("optimizer.iterations must be an integer",)),
        ({"nonsense": 1}, ("unknown field nonsense", "num_train_envs", "optimizer")),
        ({"num_train_envs": 0}, ("num_train_envs must be a positive integer",)),
    ],
)
def test_bad_config_fields_are_one_line(tmp_path, config, words):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(config))
    result = runner.invoke(app, ["pool", "build", "--config", str(path), "--out", str(tmp_path)])
    one_line_error(result, *words)
    result = runner.invoke(app, ["reproduce", "--domain", str(path), "--out", str(tmp_path)])
    one_line_error(result, "--domain", *words[1:])
