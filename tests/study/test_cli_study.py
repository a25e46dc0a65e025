import functools
import json
import shutil
import sys

import pandas as pd
import pytest
from tests.conftest import one_line_error
from tests.study.conftest import SMALL_STUDY
from typer.testing import CliRunner

from richpref.cli import app
from richpref.study.config import StudyConfig
from richpref.study.db import open_database
from richpref.study.models import Setting
from richpref.study.service import Study, export_tables

runner = CliRunner()


def _serve_args(db, study_artifacts, *extra):
    _, root, config_file = study_artifacts
    return [
        "study",
        "serve",
        "--db",
        str(db),
        "--artifacts",
        str(root),
        "--domain",
        str(config_file),
        "--queries-per-block",
        str(SMALL_STUDY.queries_per_block),
        "--validation-items",
        str(SMALL_STUDY.validation_items),
        *extra,
    ]


@pytest.mark.slow
def test_simulate_export_analyze_and_admin(study_artifacts, tmp_path):
    db = tmp_path / "cli.db"
    result = runner.invoke(app, _serve_args(db, study_artifacts, "--simulate", "4", "--no-serve"))
    assert result.exit_code == 0, result.output
    # Not a terminal: the password goes to a file only its owner reads, never to the log.
    secret = tmp_path / "cli.db.admin-password"
    assert f"admin password written to {secret} (readable by its owner only" in result.output
    password = secret.read_text().strip()
    assert len(password) >= 16 and password not in result.output
    assert secret.stat().st_mode & 0o777 == 0o600
    engine, sessions = open_database(str(db))
    people = export_tables(sessions)["participants"]
    assert len(people) == 4 and people["completed_at"].notna().all()
    study = Study(study_artifacts[0], sessions, SMALL_STUDY)
    assert study.check_admin_password(password)

    result = runner.invoke(app, ["study", "admin", "--db", str(db), "--password", "new-pass"])
    assert result.exit_code == 0 and study.check_admin_password("new-pass")

    out = tmp_path / "export"
    result = runner.invoke(
        app, ["study", "export", "--db", str(db), "--out", str(out), "--format", "parquet"]
    )
    assert result.exit_code == 0, result.output
    assert len(pd.read_parquet(out / "training.parquet")) == 4 * 2 * SMALL_STUDY.queries_per_block

    # Every participant is simulated: excluded by default, analysed with --include-simulated.
    out = tmp_path / "analysis"
    _, root, _ = study_artifacts
    analyze = ["study", "analyze", "--db", str(db), "--out", str(out), "--artifacts", str(root)]
    result = runner.invoke(app, analyze)
    assert result.exit_code == 0, result.output
    report = (out / "study_report.md").read_text()
    assert "No participant is left to analyse" in report
    assert "4 participants simulated (finished): excluded" in report
    assert (out / "study.png").exists() and len(pd.read_csv(out / "betas.csv")) == 0
    result = runner.invoke(app, [*analyze, "--include-simulated"])
    assert result.exit_code == 0, result.output
    assert (out / "study_report.md").exists() and (out / "study.png").exists()
    assert "4 of them simulated" in (out / "study_report.md").read_text()
    assert len(pd.read_csv(out / "betas.csv")) == 4
    assert pd.read_csv(out / "sample.csv")["analysed"].all()

    # More simulated participants continue the numbering; a different config is refused.
    result = runner.invoke(app, _serve_args(db, study_artifacts, "--simulate", "1", "--no-serve"))
    assert result.exit_code == 0 and "admin password" not in result.output
    assert len(export_tables(sessions)["participants"]) == 5
    result = runner.invoke(app, [*_serve_args(db, study_artifacts, "--no-serve"), "--seed", "9"])
    assert result.exit_code == 1 and "another study config" in result.output
    engine.dispose()


def test_clear_errors_for_bad_databases_and_options(study_artifacts, tmp_path):
    result = runner.invoke(app, _serve_args("nonsense://::", study_artifacts, "--no-serve"))
    assert result.exit_code == 1 and "invalid database URL" in result.output
    result = runner.invoke(app, _serve_args(tmp_path, study_artifacts, "--no-serve"))
    assert result.exit_code == 1 and "is a directory" in result.output
    result = runner.invoke(app, ["study", "analyze", "--db", str(tmp_path / "empty.db")])
    assert result.exit_code == 1 and "holds no study yet" in result.output
    result = runner.invoke(
        app, ["study", "export", "--db", str(tmp_path / "x.db"), "--format", "xls"]
    )
    assert result.exit_code != 0 and "csv or parquet" in result.output
    result = runner.invoke(
        app,
        _serve_args(tmp_path / "v.db", study_artifacts, "--no-serve", "--validation-items", "99"),
    )
    assert result.exit_code == 1 and "validation_items" in result.output


def test_db_in_a_missing_folder_is_refused_and_not_made(study_artifacts, tmp_path):
    db = str(tmp_path / "missing_folder" / "study.db")
    words = ("missing_folder", "does not exist; create it first")
    one_line_error(runner.invoke(app, _serve_args(db, study_artifacts, "--no-serve")), *words)
    one_line_error(runner.invoke(app, ["study", "admin", "--db", db, "--password", "pw"]), *words)
    out = str(tmp_path / "out")
    one_line_error(runner.invoke(app, ["study", "export", "--db", db, "--out", out]), *words)
    one_line_error(runner.invoke(app, ["study", "analyze", "--db", db, "--out", out]), *words)
    assert not (tmp_path / "missing_folder").exists() and not (tmp_path / "out").exists()


def test_unwritable_out_folders_are_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    db = str(tmp_path / "s.db")
    for command in ("export", "analyze"):
        result = runner.invoke(app, ["study", command, "--db", db, "--out", str(tmp_path / "file")])
        one_line_error(result, "--out", "file is a file, not a folder")
        under = str(tmp_path / "file" / "out")
        result = runner.invoke(app, ["study", command, "--db", db, "--out", under])
        one_line_error(result, "--out", "cannot make the folder", "is a file")


def test_postgresql_without_its_driver_is_one_line(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "psycopg2", None)  # `import psycopg2` now fails
    url = "postgresql+psycopg2://user:secret@127.0.0.1/study"
    result = runner.invoke(app, ["study", "export", "--db", url, "--out", str(tmp_path)])
    one_line_error(result, "psycopg2", "install richpref[postgres]", "pip install -e '.[postgres]'")
    assert "secret" not in result.output


def test_a_bad_domain_file_is_one_line(study_artifacts, tmp_path):
    domain = tmp_path / "domain.json"
    domain.write_text(json.dumps({"seed": "x"}))
    args = _serve_args(tmp_path / "s.db", study_artifacts, "--no-serve")
    args[args.index("--domain") + 1] = str(domain)
    one_line_error(runner.invoke(app, args), "--domain", "domain.json", "seed must be an integer")


def test_an_edited_artifact_is_one_line(study_artifacts, tmp_path):
    _, root, _ = study_artifacts
    copy = tmp_path / "artifacts"
    shutil.copytree(root, copy)
    (directory,) = copy.glob("driving-*")
    manifest = json.loads((directory / "manifest.json").read_text())
    manifest["config"]["num_truths"] = 1
    (directory / "manifest.json").write_text(json.dumps(manifest))
    args = _serve_args(tmp_path / "s.db", study_artifacts, "--no-serve")
    args[args.index("--artifacts") + 1] = str(copy)
    one_line_error(runner.invoke(app, args), "manifest.json", "recorded config hash", "rebuild")


def test_serve_synthesise_options(study_artifacts, tmp_path, monkeypatch):
    result = runner.invoke(app, ["study", "serve", "--help"], terminal_width=200)
    assert result.exit_code == 0
    assert "--synthesise" in result.output and "--synthesis-steps" in result.output
    assert "--pool-queries" in result.output
    args = _serve_args(tmp_path / "s.db", study_artifacts, "--no-serve", "--synthesis-steps", "5")
    result = runner.invoke(app, args)
    assert result.exit_code != 0 and "needs --synthesise" in result.output
    one_line_error(
        runner.invoke(app, [*args, "--synthesise", "--learn-beta"]), "beta_factors", "not built"
    )
    # The tests' synthesis sizes (the command's defaults but for --synthesis-steps), so the
    # compiled synthesis of the other tests serves this one too.
    from richpref.driving import synthesis

    small = functools.partial(synthesis.SynthesisConfig, pool_starts=2, random_starts=2)
    monkeypatch.setattr(synthesis, "SynthesisConfig", small)
    result = runner.invoke(app, [*args, "--synthesise", "--simulate", "1"])
    assert result.exit_code == 0, result.output
    assert "compiling query synthesis for the rich block" in result.output
    engine, sessions = open_database(str(tmp_path / "s.db"))
    with sessions() as session:
        stored = StudyConfig.from_json(session.get(Setting, "study_config").value)
    assert stored.synthesis == synthesis.SynthesisConfig(steps=5, pool_starts=2, random_starts=2)
    training = export_tables(sessions)["training"]
    assert len(training) == 2 * SMALL_STUDY.queries_per_block
    assert training["synthesised"].notna().any()
    engine.dispose()


def test_serve_min_travel_sets_the_criterion(study_artifacts, tmp_path):
    args = _serve_args(tmp_path / "t.db", study_artifacts, "--no-serve", "--min-travel", "0.05")
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "min_travel=0.05" in " ".join(result.output.split())
    engine, sessions = open_database(str(tmp_path / "t.db"))
    with sessions() as session:
        stored = StudyConfig.from_json(session.get(Setting, "study_config").value)
    assert stored.min_travel == 0.05
    engine.dispose()


def test_a_long_stage_that_reports_nothing_still_prints_timed_lines(capsys):
    """Start-up was silent for 116 s while an artifact built: a stage without callbacks now
    says, with the time since start, that it is still working."""
    import re
    import time

    from richpref.study.commands import _Stages

    stages = _Stages()
    stages.EVERY = 0.3
    with stages.alive("building the driving artifact"):
        time.sleep(1.6)
        stages.build("optimising", 1, 4)  # a callback moves the line on to its stage
        time.sleep(1.0)
    lines = capsys.readouterr().out.splitlines()
    alive = [line for line in lines if line.endswith("(still working)")]
    assert len(alive) >= 3, lines
    assert all(re.match(r"^\[\s*\d+\.\d s\] ", line) for line in lines)
    assert "building the driving artifact: optimising 1/4 (still working)" in alive[-1]
