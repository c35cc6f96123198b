"""The Dask executor: a local cluster of single-threaded workers, errors per task, a clean
error for a scheduler that does not answer."""

import operator
import os
import time

import pytest

from netdsl.errors import NetdslError
from netdsl.executor import SINGLE_THREAD_ENV, Executor, executor_for


@pytest.fixture(scope="module")
def executor():
    with Executor(workers=2, quiet=True) as ex:
        yield ex


def test_tasks_complete_and_one_failure_does_not_stop_the_others(executor):
    tasks = {"a": (6, 3), "b": (1, 0), "c": (5, 2)}
    got = {key: (result, error) for key, result, error in executor.run(operator.truediv, tasks)}
    assert got["a"] == (2.0, None) and got["c"] == (2.5, None)
    assert got["b"][0] is None and got["b"][1].startswith("ZeroDivisionError")


def test_a_given_executor_stays_open_and_an_own_one_is_closed(executor):
    with executor_for(executor) as ex:
        assert ex is executor
    assert executor.client is not None
    with executor_for(None, workers=1, quiet=True) as own:
        assert list(own.run(operator.neg, {"x": (3,)})) == [("x", -3, None)]
        assert own.client is not None
    assert own.client is None and own.cluster is None


def test_workers_are_single_threaded_processes(executor):
    pids = executor.worker_pids()
    assert len(pids) == 2 and os.getpid() not in pids.values()
    for name, value in SINGLE_THREAD_ENV.items():
        # a lambda, not os.environ.get: that bound method would carry this process's environ
        seen = executor.client.run(lambda key: os.environ.get(key), name)
        assert set(seen.values()) == {value}, name
    threads = executor.client.run(lambda: __import__("numba").config.NUMBA_NUM_THREADS)
    assert set(threads.values()) == {1}
    info = executor.client.scheduler_info(n_workers=-1)["workers"]
    assert {w["nthreads"] for w in info.values()} == {1}


def test_closing_restores_this_process_environment():
    before = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    ex = Executor(workers=1, quiet=True).start()
    try:
        assert os.environ.get("OMP_NUM_THREADS") == "1"      # set by the nanny to spawn
        assert os.environ.get("NUMBA_NUM_THREADS") == before["NUMBA_NUM_THREADS"]
    finally:
        ex.close()
    assert {k: os.environ.get(k) for k in SINGLE_THREAD_ENV} == before


def test_an_unreachable_scheduler_is_a_clear_error_within_seconds():
    start = time.perf_counter()
    with pytest.raises(NetdslError, match="no Dask scheduler answered"):
        Executor(scheduler="tcp://127.0.0.1:9", timeout=1.5).start()
    assert time.perf_counter() - start < 8


def test_bad_executor_options():
    with pytest.raises(NetdslError, match="exclude"):
        Executor(workers=2, scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(NetdslError, match=">= 1"):
        Executor(workers=0)


def test_an_existing_scheduler_by_address_and_by_scheduler_file(tmp_path):
    import json

    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        with Executor(scheduler=cluster.scheduler_address, quiet=True) as ex:
            assert [r for _, r, _ in ex.run(operator.mul, {0: (6, 7)})] == [42]
        path = tmp_path / "scheduler.json"
        path.write_text(json.dumps({"address": cluster.scheduler_address}))
        with Executor(scheduler=str(path), quiet=True) as ex:
            assert [r for _, r, _ in ex.run(operator.mul, {0: (2, 3)})] == [6]
    with pytest.raises(NetdslError, match="no such scheduler file"):
        Executor(scheduler=str(tmp_path / "missing.json")).start()
