"""Ctrl-C, as a real SIGINT, at each stage of a long command: stops within seconds, keeps what
is stored, ends the worker processes and prints the command that resumes."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from richpref.cli._interrupt import EXIT_CODE, resume_line

from .test_cli_experiments import TINY_JSON

RICHPREF = str(Path(sys.executable).with_name("richpref"))
WITHIN = 5.0
"""Seconds a command may take to stop after SIGINT."""


def _interrupt(
    args: list[str], marker: str, cwd: Path, *, workers: bool = False, after: float = 1.0
) -> tuple[int, float, str, list[int]]:
    """Runs ``richpref ARGS``, sends SIGINT ``after`` seconds after ``marker`` is printed.

    With ``workers``, waits (up to 30 s) until the command has child processes first.

    Returns:
        The exit status, the seconds from the signal to the exit, the output, and the pids of
        the command's child processes when the signal was sent.
    """
    process = subprocess.Popen(
        [RICHPREF, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines = []
    for line in process.stdout:
        lines.append(line)
        if marker in line:
            break
    else:
        pytest.fail(f"{marker!r} never printed:\n{''.join(lines)}")
    time.sleep(after)
    children = _workers(process.pid)
    deadline = time.perf_counter() + 30
    while workers and not children and time.perf_counter() < deadline:
        time.sleep(0.2)
        children = _workers(process.pid)
    sent = time.perf_counter()
    process.send_signal(signal.SIGINT)
    rest = process.communicate(timeout=60)[0]
    return process.returncode, time.perf_counter() - sent, "".join(lines) + rest, children


def _workers(pid: int) -> list[int]:
    """The worker processes under ``pid`` (not multiprocessing's resource tracker, which
    exits by itself once its parent has)."""
    found = []
    for child in psutil.Process(pid).children(recursive=True):
        try:
            if "resource_tracker" not in " ".join(child.cmdline()):
                found.append(child.pid)
        except psutil.NoSuchProcess:
            pass
    return found


def _alive(pids: list[int]) -> list[int]:
    """Those of ``pids`` still running (not exited, not zombies)."""
    alive = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                alive.append(pid)
        except psutil.NoSuchProcess:
            pass
    return alive


def _stopped(code: int, seconds: float, output: str, args: list[str]) -> None:
    assert code == EXIT_CODE, output
    assert seconds < WITHIN, f"took {seconds:.1f} s to stop"
    assert resume_line(["richpref", *args]) in output
    assert "Traceback" not in output and "Exception ignored" not in output, output


@pytest.mark.slow
def test_ctrl_c_during_the_build_mid_preset_and_the_analysis(tmp_path, quick_run):
    (tmp_path / "tiny.json").write_text(json.dumps(TINY_JSON))
    args = ["simulate", "oracle", "--scale", "quick", "--domain", "tiny.json"]
    args += ["--out", "out", "--artifacts", "arts", "--workers", "2"]
    # during the artifact build: nothing half-written is left to be mistaken for an artifact
    code, seconds, output, _ = _interrupt(args, "artifact: ", tmp_path, after=0.2)
    _stopped(code, seconds, output, args)
    assert not list((tmp_path / "arts").glob("driving-*"))
    # mid-preset, with worker processes: they are ended too
    marker = "artifact: regret tables: done"
    code, seconds, output, children = _interrupt(args, marker, tmp_path, workers=True)
    _stopped(code, seconds, output, args)
    assert children and not _alive(children)
    stored = len(list((tmp_path / "out" / "results" / "oracle").glob("*.parquet")))
    # the resume computes only what is missing
    again = subprocess.run([RICHPREF, *args], cwd=tmp_path, capture_output=True, text=True)
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"{6 - stored} tasks computed, {stored} already done" in again.stdout
    # during the analysis of the suite's quick run
    shutil.copytree(quick_run.out, tmp_path / "runs")
    code, seconds, output, _ = _interrupt(["analyze", "runs"], "statistics of", tmp_path)
    _stopped(code, seconds, output, ["analyze", "runs"])
