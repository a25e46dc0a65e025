"""Ctrl-C that stops a long command within seconds, keeps what is stored and says how to resume.

Every long command (``reproduce``, ``simulate``, ``analyze``, ``pool build``) runs inside
:func:`stoppable`. On SIGINT:

* the main thread gets a ``KeyboardInterrupt`` as usual; the executors then cancel the tasks
  not started and end their worker processes instead of waiting for them
  (:mod:`~richpref.experiments.executors`), and the command prints the line that resumes it
  and exits with status 130;
* a signal that arrives inside a garbage-collector callback (JAX registers one, and an
  exception raised there is printed as "Exception ignored" and dropped) is delivered again a
  moment later, outside it;
* a watchdog makes sure of it: if the process is still running :data:`GRACE` seconds later
  (the interrupt fell inside a long compiled JAX call, say), it prints the same line, ends
  the child processes and exits;
* a second Ctrl-C exits at once, the same way.

Nothing is lost that was complete: results, beliefs, manifests and artifacts are all written
to a temporary name and renamed into place, so an interrupted write leaves no partial file,
and a rerun of the same command computes only what is missing.
"""

from __future__ import annotations

import _thread
import contextlib
import logging
import multiprocessing
import os
import shlex
import signal
import sys
import threading
from collections.abc import Iterator

GRACE = 3.0
"""Seconds the main thread has to stop by itself after a Ctrl-C."""

EXIT_CODE = 130
"""The status of a command stopped by SIGINT (128 + 2, as shells report it)."""


def resume_line(argv: list[str] | None = None) -> str:
    """The message an interrupted command ends with: the command that resumes it."""
    argv = sys.argv if argv is None else argv
    command = shlex.join(["richpref", *argv[1:]])
    return f"interrupted: everything stored so far is kept; resume with: {command}"


def _in_gc_callback(frame) -> bool:
    """Whether ``frame`` runs inside a garbage-collector callback (JAX registers one).

    An exception raised in a ``gc.callbacks`` function is printed as "Exception ignored" and
    dropped, so a Ctrl-C that arrives there would be lost.
    """
    for _ in range(8):
        if frame is None:
            return False
        if "gc_callback" in frame.f_code.co_name:
            return True
        frame = frame.f_back
    return False


def _end_children() -> None:
    """Ends this process's child processes (worker pools, a local Dask cluster)."""
    for child in multiprocessing.active_children():
        with contextlib.suppress(Exception):
            child.terminate()


def _exit_now(message: str) -> None:
    """Prints ``message``, ends the children and exits with :data:`EXIT_CODE` at once.

    ``os._exit`` skips the interpreter's shutdown: with a JAX compilation still running on
    another thread, that shutdown can crash (SIGSEGV). Nothing is lost by skipping it:
    every file richpref writes is complete when it gets its name.
    """
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    logging.shutdown()
    sys.stderr.write(message + "\n")
    sys.stderr.flush()
    _end_children()
    os._exit(EXIT_CODE)


@contextlib.contextmanager
def stoppable(message: str | None = None) -> Iterator[None]:
    """Runs a command so that Ctrl-C stops it within :data:`GRACE` seconds (module docstring).

    Args:
        message: what to print when interrupted; by default :func:`resume_line`.

    On SIGINT the process prints the message and exits with status :data:`EXIT_CODE`
    (``os._exit``: see :func:`_exit_now`).
    """
    text = message or resume_line()
    if threading.current_thread() is not threading.main_thread():
        yield  # signals reach the main thread only (a test runner's thread, say)
        return
    interrupted = threading.Event()

    def watchdog() -> None:
        if not done.wait(GRACE):
            _exit_now(text)

    def handler(signum, frame) -> None:
        if _in_gc_callback(frame):  # raised there, it would be "ignored": deliver it again
            threading.Timer(0.05, _thread.interrupt_main, (signal.SIGINT,)).start()
            return
        if interrupted.is_set():
            _exit_now(text)
        interrupted.set()
        threading.Thread(target=watchdog, name="richpref-interrupt", daemon=True).start()
        raise KeyboardInterrupt

    done = threading.Event()
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
        if interrupted.is_set():  # the interrupt was swallowed, and the work ended anyway
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        _exit_now(text)
    finally:
        done.set()
        signal.signal(signal.SIGINT, previous)
