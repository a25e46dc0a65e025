"""Progress that behaves under nohup, SLURM and CI: bars in a terminal, log lines elsewhere.

In a terminal a command shows Rich's progress bars. When its output is not a terminal (a
file, a pipe, a batch system's log) bars are useless: they print nothing until they finish.
There :class:`LogProgress` takes their place with the same calls (``add_task``, ``update``,
``stop``, a context manager) and writes through :mod:`logging` instead: a line when a stage
starts, a line when it ends, and a progress line for every unfinished stage at least every
:data:`EVERY` seconds (done of total, rate, elapsed, ETA), from a timer thread, so a long
stage that reports nothing still shows it is alive.

:func:`configure_logging` sets where the lines go (``--log-file``, else standard output, so
``richpref reproduce > run.log`` keeps them in order with the rest) and at what level
(``--log-level``; INFO when the output is not a terminal or goes to a file, else WARNING, so
that log lines never tear through the bars).
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

EVERY = 30.0
"""Seconds between progress lines of an unfinished stage."""

LOGGER = logging.getLogger("richpref")
FORMAT = "%(asctime)s %(levelname)s %(message)s"
LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


def configure_logging(level: str | None, log_file: Path | None, terminal: bool) -> None:
    """Sends richpref's log lines to ``log_file`` (or standard output) at ``level``.

    Args:
        level: one of :data:`LEVELS`; None for INFO where the output is not a terminal or
            goes to a file, WARNING in a terminal.
        log_file: a file to append the lines to, or None for standard output.
        terminal: whether standard output is a terminal.

    Raises:
        ValueError: for a level that is not one of :data:`LEVELS`.
    """
    if level is None:
        level = "WARNING" if terminal and log_file is None else "INFO"
    if level.upper() not in LEVELS:
        raise ValueError(f"--log-level must be one of {', '.join(LEVELS)}, got {level!r}.")
    for handler in list(LOGGER.handlers):
        LOGGER.removeHandler(handler)
        handler.close()
    handler = (
        logging.FileHandler(log_file, encoding="utf-8")
        if log_file is not None
        else _CurrentStdout()
    )
    handler.setFormatter(logging.Formatter(FORMAT, "%Y-%m-%d %H:%M:%S"))
    LOGGER.addHandler(handler)
    LOGGER.setLevel(level.upper())
    LOGGER.propagate = False


class _CurrentStdout(logging.StreamHandler):
    """Writes to whatever ``sys.stdout`` is when a line comes (a test runner swaps it)."""

    @property
    def stream(self):
        return sys.stdout

    @stream.setter
    def stream(self, value) -> None:
        pass


@dataclass
class _Stage:
    description: str
    total: float | None
    completed: float = 0.0
    rate: str = ""
    began: float = 0.0
    finished: bool = False
    fields: dict = field(default_factory=dict)


class LogProgress:
    """Rich ``Progress``'s calls, written as log lines (module docstring).

    Args:
        logger: where the lines go.
        every: seconds between progress lines of an unfinished stage.
        clock: the time source (seconds), for tests.
    """

    def __init__(
        self,
        logger: logging.Logger = LOGGER,
        every: float = EVERY,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger, self._every, self._clock = logger, every, clock
        self._stages: list[_Stage] = []
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._timer: threading.Thread | None = None

    def __enter__(self) -> LogProgress:
        self._timer = threading.Thread(target=self._tick, name="richpref-progress", daemon=True)
        self._timer.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def add_task(self, description: str, total: float | None = None, **fields) -> int:
        """Starts a stage; returns its id for :meth:`update`."""
        with self._lock:
            self._stages.append(
                _Stage(description, total, rate=str(fields.pop("rate", "")), began=self._clock())
            )
            task = len(self._stages) - 1
        self._logger.info("%s: started", description)
        return task

    def update(
        self,
        task: int,
        *,
        completed: float | None = None,
        total: float | None = None,
        advance: float | None = None,
        description: str | None = None,
        **fields,
    ) -> None:
        """Records a stage's progress; its last line is written when it completes."""
        with self._lock:
            stage = self._stages[task]
            if total is not None:
                stage.total = total
            if completed is not None:
                stage.completed = completed
            if advance is not None:
                stage.completed += advance
            if description is not None:
                stage.description = description
            if "rate" in fields:
                stage.rate = str(fields["rate"])
            done = stage.total is not None and stage.completed >= stage.total and not stage.finished
            if done:
                stage.finished = True
        if done:
            self._logger.info("%s: done, %s", stage.description, self._line(stage))

    def stop(self) -> None:
        """Stops the timer; stages still unfinished get a last line."""
        if self._stopped.is_set():
            return
        self._stopped.set()
        if self._timer is not None:
            self._timer.join(timeout=1.0)
        with self._lock:
            open_stages = [s for s in self._stages if not s.finished]
        for stage in open_stages:
            self._logger.info("%s: stopped at %s", stage.description, self._line(stage))

    def log_progress(self) -> None:
        """Writes the progress line of every unfinished stage (the timer's work)."""
        with self._lock:
            lines = [(s.description, self._line(s)) for s in self._stages if not s.finished]
        for description, line in lines:
            self._logger.info("%s: %s", description, line)

    def _tick(self) -> None:
        while not self._stopped.wait(self._every):
            self.log_progress()

    def _line(self, stage: _Stage) -> str:
        elapsed = self._clock() - stage.began
        parts = [
            f"{stage.completed:g}/{stage.total:g}"
            if stage.total is not None
            else f"{stage.completed:g} done"
        ]
        if stage.rate:
            parts.append(stage.rate)
        parts.append(f"{_duration(elapsed)} elapsed")
        if stage.total and 0 < stage.completed < stage.total:
            remaining = elapsed * (stage.total - stage.completed) / stage.completed
            parts.append(f"ETA {_duration(remaining)}")
        return ", ".join(parts)


def _duration(seconds: float) -> str:
    """``75.0`` -> ``"1 min 15 s"``."""
    seconds = max(0, round(seconds))
    minutes, seconds = divmod(seconds, 60)
    hours, minutes = divmod(minutes, 60)
    if hours:
        return f"{hours} h {minutes} min"
    return f"{minutes} min {seconds} s" if minutes else f"{seconds} s"
