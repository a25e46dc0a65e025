"""Task functions for fault-injection tests; importable by worker processes."""

import pathlib
import time

from richpref.experiments.runner import execute


def fail_once(task, markers: str):
    """Raises the first time it sees a task (remembered by a marker file in ``markers``)."""
    marker = pathlib.Path(markers) / task.key
    if not marker.exists():
        marker.write_text("failed once")
        raise RuntimeError(f"injected failure of {task.key}")
    return execute(task)


def slow(task, seconds: float):
    """Sleeps before executing, so that a test can kill the worker mid-task."""
    time.sleep(seconds)
    return execute(task)


def fail_for(task, key: str):
    """Fails for the task whose key is ``key``; executes every other task."""
    if task.key == key:
        raise RuntimeError(f"injected permanent failure of {task.key}")
    return execute(task)
