"""Progress under nohup, SLURM and CI: log lines when the output is not a terminal."""

from __future__ import annotations

import json
import logging
import time

import pytest
from tests.domains.test_artifact_cli import TINY
from typer.testing import CliRunner

from richpref.cli import app
from richpref.cli._progress import LogProgress, _duration, configure_logging


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_stages_log_a_start_progress_and_an_end(caplog):
    clock = Clock()
    logger = logging.getLogger("richpref.test.progress")
    with caplog.at_level(logging.INFO, logger=logger.name):
        with LogProgress(logger, every=3600, clock=clock) as bars:
            task = bars.add_task("noisy (quick)", total=None, rate="")
            clock.now = 10.0
            bars.update(task, completed=5, total=20, rate="2.0 runs/s")
            bars.log_progress()  # what the timer writes every 30 s
            clock.now = 40.0
            bars.update(task, completed=20, total=20)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "noisy (quick): started"
    assert lines[1] == "noisy (quick): 5/20, 2.0 runs/s, 10 s elapsed, ETA 30 s"
    assert lines[2] == "noisy (quick): done, 20/20, 2.0 runs/s, 40 s elapsed"
    assert len(lines) == 3  # a finished stage gets no "stopped" line


def test_the_timer_writes_a_line_while_a_stage_reports_nothing(caplog):
    logger = logging.getLogger("richpref.test.timer")
    with caplog.at_level(logging.INFO, logger=logger.name):
        with LogProgress(logger, every=0.05) as bars:
            bars.add_task("a long stage", total=4)
            time.sleep(0.3)
    lines = [r.getMessage() for r in caplog.records]
    assert sum(line.startswith("a long stage: 0/4") for line in lines) >= 2
    assert lines[-1].startswith("a long stage: stopped at 0/4")


def test_durations_read_as_people_write_them():
    assert [_duration(s) for s in (0.4, 59, 75, 3725)] == ["0 s", "59 s", "1 min 15 s", "1 h 2 min"]


def test_the_level_and_file_are_checked_and_used(tmp_path):
    with pytest.raises(ValueError, match="--log-level"):
        configure_logging("LOUD", None, terminal=False)
    log = tmp_path / "run.log"
    configure_logging(None, log, terminal=True)  # a file gets INFO even from a terminal
    logging.getLogger("richpref.x").info("hello")
    assert "INFO hello" in log.read_text()
    configure_logging(None, None, terminal=False)


def test_a_piped_command_logs_its_stages(tmp_path):
    log = tmp_path / "run.log"
    out = tmp_path / "out"
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps(TINY))
    build = ["pool", "build", "--domain", "gymnasium:Pendulum-v1", "--horizon", "5"]
    build += ["--features", "richpref.domains.classic_control:PENDULUM"]
    result = CliRunner().invoke(
        app, ["--log-file", str(log), *build, "--config", str(config), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    text = log.read_text()
    assert ": started" in text and ": done, " in text
    bad = CliRunner().invoke(app, ["--log-level", "LOUD", "pool", "info", str(out)])
    assert bad.exit_code == 2 and "--log-level" in bad.output
