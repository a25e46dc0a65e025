"""A real two-worker Dask LocalCluster on 127.0.0.1."""

import functools
import os
import signal
import threading
import time

import pandas as pd
import pytest

from richpref.experiments.executors import run_tasks
from richpref.experiments.runner import make_tasks
from richpref.experiments.storage import ResultStore

from . import flaky
from .conftest import TINY_SCALE

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def tasks(small_artifact, noisy_preset):
    domain, directory = small_artifact
    return make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=2)


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
    ) as cluster:
        yield cluster


@pytest.fixture(scope="module")
def reference(tmp_path_factory, tasks):
    store = ResultStore(tmp_path_factory.mktemp("inline"))
    run_tasks(tasks, store, executor="inline")
    return store.read()


@pytest.mark.slow
def test_dask_results_equal_in_process(tmp_path, tasks, cluster, reference):
    store = ResultStore(tmp_path)
    summary = run_tasks(tasks, store, executor="dask", scheduler=cluster.scheduler_address)
    assert summary.computed == len(tasks)
    pd.testing.assert_frame_equal(store.read(), reference)


@pytest.mark.slow
def test_own_local_cluster(tmp_path, tasks, reference):
    store = ResultStore(tmp_path)
    run_tasks(tasks[:2], store, executor="dask", workers=2)
    got = store.read()
    assert len(got) == sum(len(t.truths) * (t.num_queries + 1) for t in tasks[:2])
    expected = reference[reference["task"].isin({t.key for t in tasks[:2]})]
    pd.testing.assert_frame_equal(got, expected.reset_index(drop=True))


@pytest.mark.slow
def test_a_task_failing_once_is_retried(tmp_path, tasks, cluster, reference):
    markers = tmp_path / "markers"
    markers.mkdir()
    store = ResultStore(tmp_path / "out")
    fn = functools.partial(flaky.fail_once, markers=str(markers))
    run_tasks(tasks, store, executor="dask", scheduler=cluster.scheduler_address, fn=fn)
    assert len(list(markers.iterdir())) == len(tasks)  # every task failed once...
    pd.testing.assert_frame_equal(store.read(), reference)  # ...and all were redone


@pytest.mark.slow
def test_a_killed_worker_loses_no_results(tmp_path, tasks, reference):
    store = ResultStore(tmp_path)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
    ) as cluster:
        with distributed.Client(cluster) as client:
            pids = list(client.run(os.getpid).values())

        def kill_one_worker():
            time.sleep(1.0)  # while the first tasks are running
            os.kill(pids[0], signal.SIGKILL)

        killer = threading.Thread(target=kill_one_worker)
        killer.start()
        fn = functools.partial(flaky.slow, seconds=1.5)
        run_tasks(tasks, store, executor="dask", scheduler=cluster.scheduler_address, fn=fn)
        killer.join()
    pd.testing.assert_frame_equal(store.read(), reference)


@pytest.mark.slow
def test_the_reproduce_tutorial_runs_on_a_local_cluster(
    tmp_path, small_domain, monkeypatch, capsys
):
    """examples/reproduce.py, the Dask walk-through, at its tiny size: its own LocalCluster."""
    import pathlib
    import runpy
    import sys

    from tests.conftest import SMALL

    from richpref.driving import artifact

    arts = tmp_path / "arts"  # the suite's small domain, where the script will look for it
    artifact.save(small_domain, artifact.artifact_dir(SMALL, arts))
    examples = pathlib.Path(__file__).resolve().parents[2] / "examples"
    out = tmp_path / "runs"
    argv = ["reproduce.py", "--tiny", "--out", str(out), "--artifacts", str(arts)]
    monkeypatch.setattr(sys, "argv", argv)
    runpy.run_path(str(examples / "reproduce.py"), run_name="__main__")
    printed = capsys.readouterr().out
    assert len(list(arts.iterdir())) == 1  # its tiny domain is the suite's: loaded, not built
    # a task per arm (6), each 2 truths x 5 answer counts (0 to 4)
    assert "oracle: 6 tasks run, 0 already stored, 60 rows" in printed
    assert "the paper's claims:" in printed and "not run" in printed
    report = (out / "report.md").read_text()
    assert "## Claims" in report and "## oracle" in report
    results = pd.read_parquet(next((out / "results" / "oracle").glob("*.parquet")))
    assert results.regret.notna().all()
