"""Executing tasks: in-process, on a local process pool, or on a Dask distributed cluster.

Whatever the executor, results come back to the calling process, which writes each task's
shard as soon as it arrives (:class:`~richpref.experiments.storage.ResultStore`): a crash or an
interruption loses at most the tasks in flight, and a rerun computes only what is missing. On
Ctrl-C the process pool's workers (which ignore SIGINT themselves) are ended at once and the
tasks not started are cancelled, rather than waited for.

* ``inline``: one task after another in this process (debugging, tests).
* ``process``: a local pool of ``workers`` processes (default: all cores), one BLAS thread
  each so that they do not oversubscribe the cores.
* ``dask``: a Dask distributed cluster: ``scheduler="tcp://HOST:PORT"`` connects to a
  running one (e.g. started by dask-jobqueue on SLURM); without it a ``LocalCluster`` of
  ``workers`` single-threaded worker processes is started on 127.0.0.1 for the run. Failed
  tasks are retried (``retries``), and tasks of a worker that dies are rescheduled.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from richpref.errors import TaskFailedError
from richpref.experiments.runner import Task, execute
from richpref.experiments.storage import ResultStore

EXECUTORS = ("inline", "process", "dask")
Progress = Callable[[int, int, float], None]
"""``progress(done, total, runs_per_second)``, called after each task is stored."""

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class RunSummary:
    """What :func:`run_tasks` did."""

    total: int
    skipped: int
    computed: int
    seconds: float


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Sets one BLAS thread in the environment that child processes inherit."""
    saved = {var: os.environ.get(var) for var in _THREAD_VARS}
    os.environ.update({var: "1" for var in _THREAD_VARS})
    try:
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def run_tasks(
    tasks: Sequence[Task],
    store: ResultStore,
    *,
    executor: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    retries: int = 2,
    progress: Progress | None = None,
    fn: Callable[[Task], object] = execute,
) -> RunSummary:
    """Runs every task whose shard is missing and stores the results as they arrive.

    Args:
        tasks: the tasks.
        store: where results go; complete shards are skipped.
        executor: ``"inline"``, ``"process"`` or ``"dask"``.
        workers: processes (``process``) or local Dask workers; default: all cores.
        scheduler: a Dask scheduler address (``dask`` only).
        retries: how often Dask retries a failed task.
        progress: called after each stored task.
        fn: the function run on each task (default :func:`~richpref.experiments.runner.execute`;
            must be importable by worker processes).

    Returns:
        Counts and wall time.

    Raises:
        ValueError: for an unknown executor.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {EXECUTORS}.")
    pending = [task for task in tasks if not store.is_done(task)]
    start = time.perf_counter()
    report = progress or (lambda done, total, rate: None)
    counts = {"tasks": len(tasks) - len(pending), "runs": 0}

    def stored(task: Task, table) -> None:
        store.write(task, table)
        counts["tasks"] += 1
        counts["runs"] += len(task.truths)
        rate = counts["runs"] / max(time.perf_counter() - start, 1e-9)
        report(counts["tasks"], len(tasks), rate)

    report(counts["tasks"], len(tasks), 0.0)
    workers = workers or os.cpu_count() or 1
    if not pending:
        pass  # everything is stored already
    elif executor == "inline":
        for task in pending:
            stored(task, fn(task))
    elif executor == "process":
        context = multiprocessing.get_context("spawn")  # JAX and fork do not mix
        with _single_threaded_children():
            pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_ignore_sigint)
        try:
            futures = {pool.submit(fn, task): task for task in pending}
            _collect(as_completed(futures), futures, stored)
        except BaseException:  # Ctrl-C (or a failure): stop now, do not wait for the tasks
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True)
    else:
        _run_dask(fn, pending, stored, workers, scheduler, retries)
    return RunSummary(
        len(tasks), len(tasks) - len(pending), len(pending), time.perf_counter() - start
    )


def _ignore_sigint() -> None:
    """A worker process ignores Ctrl-C: the parent stops it (a terminal signals them all)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancels the tasks not started and ends the workers, without waiting for them."""
    processes = dict(getattr(pool, "_processes", None) or {})  # before shutdown forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes.values():
        with contextlib.suppress(Exception):
            process.terminate()


# TaskFailedError: defined in richpref.errors (the one error root), re-exported here.


def _collect(completed, futures: dict, stored) -> None:
    """Stores each finished task's results; failures are raised only after all the others."""
    failures = []
    for future in completed:
        task = futures[future]
        try:
            result = future.result()
        except Exception as error:  # a failed task must not cost the others their results
            failures.append((task, error))
            continue
        stored(task, result)
    if failures:
        task, error = failures[0]
        raise TaskFailedError(
            f"{len(failures)} of {len(futures)} tasks failed (the others were stored; rerun to "
            f"retry the failed ones). First: task {task.key} ({task.arm.name}): {error!r}"
        ) from error


def _run_dask(fn, pending, stored, workers: int, scheduler: str | None, retries: int) -> None:
    from dask.distributed import Client, LocalCluster
    from dask.distributed import as_completed as dask_completed

    with contextlib.ExitStack() as stack:
        if scheduler is None:
            with _single_threaded_children():
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=workers,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=":0",
                    )
                )
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(scheduler))
        futures = {
            client.submit(
                fn, task, key=f"richpref-{task.key}-{uuid.uuid4().hex[:8]}", retries=retries
            ): task
            for task in pending
        }
        _collect(dask_completed(futures), futures, stored)
