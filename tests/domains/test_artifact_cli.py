"""Domain artifacts (save, load, keyed by hash) and the CLI for any domain."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from tests.conftest import one_line_error
from typer.testing import CliRunner

from richpref.cli import app
from richpref.domains import FeatureDomainConfig, GymnasiumSource, build_feature_domain
from richpref.domains import artifact as domain_artifact
from richpref.domains.classic_control import PENDULUM

runner = CliRunner(env={"COLUMNS": "200"})  # usage errors' boxes on one line each
TINY = {
    "num_train_situations": 4,
    "num_test_situations": 2,
    "num_hypotheses": 24,
    "num_truths": 6,
    "num_plausible": 7,
    "scale_samples": 8,
}
FEATURES = "richpref.domains.classic_control:PENDULUM"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A tiny Pendulum-v1 artifact built by the CLI: its directory."""
    root = tmp_path_factory.mktemp("gym")
    config = root / "tiny.json"
    config.write_text(json.dumps(TINY))
    args = ["pool", "build", "--domain", "gymnasium:Pendulum-v1", "--features", FEATURES]
    result = runner.invoke(
        app, [*args, "--horizon", "15", "--config", str(config), "--out", str(root / "a")]
    )
    assert result.exit_code == 0, result.output
    (directory,) = (root / "a").glob("gymnasium-*")
    again = runner.invoke(
        app, [*args, "--horizon", "15", "--config", str(config), "--out", str(root / "a")]
    )
    assert again.exit_code == 0 and "up to date" in again.output
    return directory


def test_an_artifact_holds_the_domain_it_was_built_from(built, tmp_path):
    domain = domain_artifact.load(built)
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=15)
    fresh = build_feature_domain(source, domain_artifact.config_from_dict(TINY))
    for name in domain_artifact.ARRAY_NAMES:
        np.testing.assert_array_equal(getattr(domain, name), getattr(fresh, name), err_msg=name)
    assert domain.feature_names == PENDULUM.names
    assert built.name == domain_artifact.artifact_dir(source, fresh.config, built.parent).name
    _, directory, made = domain_artifact.load_or_build(source, fresh.config, built.parent)
    assert not made and directory == built
    # a changed config is another artifact
    other = dataclasses.replace(fresh.config, seed=1)
    assert domain_artifact.artifact_dir(source, other, built.parent) != built


def test_a_corrupt_or_foreign_artifact_is_refused(built, tmp_path):
    copy = tmp_path / "copy"
    domain = domain_artifact.load(built)
    domain_artifact.save(domain, copy)
    with np.load(copy / "arrays.npz") as data:
        arrays = dict(data)
    arrays["delta_phi"] = arrays["delta_phi"] * 2
    np.savez_compressed(copy / "arrays.npz", **arrays)
    with pytest.raises(domain_artifact.ArtifactError, match="SHA-256"):
        domain_artifact.load(copy)
    (tmp_path / "empty").mkdir()
    with pytest.raises(domain_artifact.ArtifactError, match="not a richpref artifact"):
        domain_artifact.load(tmp_path / "empty")
    with pytest.raises(domain_artifact.DomainArtifactError, match="unknown domain config field"):
        domain_artifact.config_from_dict({"num_envs": 3})
    unnamed = dataclasses.replace(PENDULUM, spec=None)
    with pytest.raises(domain_artifact.DomainArtifactError, match="no spec"):
        domain_artifact.describe_source(GymnasiumSource("Pendulum-v1", unnamed, horizon=5))


def test_info_render_and_simulate_work_on_any_artifact(built, tmp_path):
    info = runner.invoke(app, ["pool", "info", str(built)])
    assert info.exit_code == 0 and "upright" in info.output and "queries" in info.output
    for suffix in ("png", "gif"):
        out = tmp_path / f"q.{suffix}"
        result = runner.invoke(app, ["render", str(built), "--query", "2", "--out", str(out)])
        assert result.exit_code == 0, result.output
        assert out.stat().st_size > 1000
    runs = tmp_path / "runs"
    result = runner.invoke(
        app,
        ["simulate", "oracle", "--domain", str(built), "--executor", "inline", "--out", str(runs)],
    )
    assert result.exit_code == 0, result.output
    import pandas as pd

    table = pd.concat(pd.read_parquet(p) for p in (runs / "results" / "oracle").glob("*.parquet"))
    assert set(table.arm) >= {"comparison", "rich"} and table.regret.notna().all()
    manifest = json.loads((runs / "manifest.json").read_text())
    assert manifest["preset:oracle"]["artifact"] == str(built)


def test_bad_domain_arguments_are_one_line_errors(built, tmp_path):
    build = ["pool", "build", "--out", str(tmp_path / "a")]
    result = runner.invoke(app, [*build, "--domain", "gymnasium:Pendulum-v1", "--horizon", "5"])
    assert result.exit_code == 2 and "--features" in result.output
    result = runner.invoke(
        app, [*build, "--domain", "gymnasium:NoSuch-v0", "--features", FEATURES, "--horizon", "5"]
    )
    one_line_error(result, "NoSuch-v0")
    result = runner.invoke(
        app, [*build, "--domain", "gymnasium:Pendulum-v1", "--features", "x:y", "--horizon", "5"]
    )
    one_line_error(result, "cannot import")
    result = runner.invoke(app, [*build, "--features", FEATURES])
    assert result.exit_code == 2 and "Gymnasium domains" in result.output
    result = runner.invoke(app, [*build, "--domain", "mujoco"])
    assert result.exit_code == 2 and "gymnasium:ENV_ID" in result.output
    result = runner.invoke(
        app, ["render", str(built), "--query", "999", "--out", str(tmp_path / "q.png")]
    )
    assert result.exit_code == 2 and "queries" in result.output
    config = FeatureDomainConfig()
    assert config.num_hypotheses == 200  # the default size BENCHMARKS.md times


def test_the_demo_teaches_any_artifact(built, tmp_path):
    result = runner.invoke(app, ["demo", "--domain", str(built), "--queries", "6", "--runs", "3"])
    assert result.exit_code == 0, result.output
    assert "oracle rich" in result.output and "noisy comparison" in result.output
    one_line_error(runner.invoke(app, ["demo", "--domain", str(tmp_path)]), "--domain")


class FactoryPointMass:
    """A pure-NumPy source that describes itself by a factory (so its artifact can be loaded)."""

    def __new__(cls, *args, **kwargs):
        from tests.domains.test_domains import PointMass

        class Described(PointMass):
            def describe(self):
                return {"factory": "tests.domains.test_artifact_cli:FactoryPointMass"}

        return Described()


def test_a_custom_source_saves_and_loads_through_its_factory(tmp_path):
    from tests.domains.test_domains import SMALL, PointMass

    source = FactoryPointMass()
    domain, directory, made = domain_artifact.load_or_build(source, SMALL, tmp_path)
    again, same, made_again = domain_artifact.load_or_build(source, SMALL, tmp_path)
    assert made and not made_again and same == directory
    np.testing.assert_array_equal(again.delta_phi, domain.delta_phi)
    with pytest.raises(domain_artifact.DomainArtifactError, match="factory"):
        domain_artifact.describe_source(PointMass())  # no describe(): cannot be saved
    # an artifact whose source's code changed since it was built is refused: its manifest
    # is consistent, but records another code hash than the source's code has now
    directory = shutil.copytree(directory, tmp_path / "moved")  # a name that is no hash
    manifest = json.loads((directory / "manifest.json").read_text())
    manifest["source"]["code"] = "0" * 16
    manifest["hash"] = domain_artifact.domain_hash(manifest["source"], SMALL)
    (directory / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(domain_artifact.ArtifactError, match="code changed"):
        domain_artifact.load(directory)
    manifest["hash"] = "0" * 16  # an edited hash
    (directory / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(domain_artifact.ArtifactError, match="recorded config hash"):
        domain_artifact.load(directory)


def test_gymnasium_records_the_actions_it_applied():
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=4)
    trajectory = source.rollout(0, np.full((4, 1), 10.0))
    np.testing.assert_array_equal(trajectory.actions, np.full((4, 1), 2.0))
    assert source.features(trajectory)[2] == pytest.approx(1.0)  # effort: |torque| / 2


EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "custom_domain.py"


def _point_mass_module() -> str:
    """The tutorial's source, as it stands in examples/custom_domain.py, as a module."""
    text = EXAMPLE.read_text()
    source = text.split("# --8<-- [start:source]\n", 1)[1].split("# --8<-- [end:source]", 1)[0]
    return "import numpy as np\n\nfrom richpref.domains import Trajectory\n\n\n" + source


def test_your_own_source_builds_and_simulates_from_the_command(tmp_path, monkeypatch):
    import sys

    monkeypatch.setattr(sys, "path", list(sys.path))  # the command adds the current folder
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my_domains.py").write_text(_point_mass_module())
    (tmp_path / "tiny.json").write_text(json.dumps(TINY))
    build = ["pool", "build", "--domain", "my_domains:PointMass", "--config", "tiny.json"]
    result = runner.invoke(app, [*build, "--out", "arts"])
    assert result.exit_code == 0, result.output
    (directory,) = [p for p in (tmp_path / "arts").iterdir() if p.is_dir()]
    domain = domain_artifact.load(directory)
    assert domain.feature_names == ("position", "effort", "wiggle")
    again = runner.invoke(app, [*build, "--out", "arts"])
    assert again.exit_code == 0 and "up to date" in again.output
    simulate = ["simulate", "noisy", "--domain", str(directory), "--executor", "inline"]
    simulated = runner.invoke(app, [*simulate, "--truths", "3", "--seeds", "1", "--queries", "6"])
    assert simulated.exit_code == 0, simulated.output
    assert "9 tasks computed" in simulated.output  # an arm per task, 3 truths in each
    sys.modules.pop("my_domains", None)
    # The report is about the point mass: its own features and the truth-level contrast of
    # rich queries against comparisons, and no claim of the paper (they are about driving).
    analyzed = runner.invoke(app, ["analyze", "runs"])
    assert analyzed.exit_code == 0, analyzed.output
    assert "no claim of the paper is judged" in analyzed.output
    report = (tmp_path / "runs" / "report.md").read_text()
    assert report.startswith("# richpref on point-mass: rich queries against comparisons")
    assert "position (ending far to the right), effort (pushing hard)" in report
    assert "## Claims" not in report and "Fig. 2" not in report.split("## noisy")[0]
    headline = report.split("## Rich queries against comparisons", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in headline.splitlines() if line.startswith("| noisy |")]
    assert len(rows) == 4 and all("/3 truths b > a" in row for row in rows)  # a row a measure
    assert "### What each arm asks" in report  # the asked-query profile, on its features
    assert "| arm | position | effort | wiggle | distinct queries |" in report
    assert not (tmp_path / "runs" / "claims.csv").exists()
    # A new process, from this folder, finds the module the artifact was built from ...
    import subprocess

    command = [sys.executable, "-m", "richpref.cli", "pool", "info", str(directory)]
    info = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path)
    assert info.returncode == 0 and "point-mass" in info.stdout, info.stdout + info.stderr
    # ... and from elsewhere it says how to make it importable, not that it is corrupt
    elsewhere = subprocess.run(
        [*command[:-1], str(directory.resolve())], capture_output=True, text=True, cwd="/"
    )
    assert elsewhere.returncode == 1
    assert "cannot import its source's module 'my_domains'" in elsewhere.stdout
    assert "PYTHONPATH" in elsewhere.stdout and "corrupt" not in elsewhere.stdout


def test_a_factory_that_is_not_there_is_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["pool", "build", "--domain", "no_such_module:Thing"])
    one_line_error(result, "no_such_module:Thing", "cannot import it")
    result = runner.invoke(app, ["pool", "build", "--domain", "nocolon"])
    assert result.exit_code == 2 and "module:factory" in result.output
