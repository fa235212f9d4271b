"""boomsim.workers.WorkerPool on its own: results and exceptions come back, a worker that dies fails only its
task, an overrun task has its worker killed, and each lost worker is replaced. And DaskExecutor: a run that
finished keeps its result when its worker dies before the driver fetched it, and one that started is not
run again after its worker died."""

import os
import signal
import time
from pathlib import Path

import pytest

from boomsim.workers import WorkerCrashed, WorkerOverran, WorkerPool, describe_exit, start_clock


def square(x):
    return x * x


def fail(message):
    raise ValueError(message)


def die(code):
    os._exit(code)


def hang(seconds):
    time.sleep(seconds)
    return "woke"


def clocked_hang(seconds):
    start_clock()
    return hang(seconds)


def pid():
    return os.getpid()


def clocked_echo(task):
    start_clock(task["clock_key"])
    return {"run_id": task["run_id"]}


@pytest.fixture
def pool(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).parent))    # the workers import this module
    p = WorkerPool(2)
    yield p
    p.shutdown(wait=True, cancel_futures=True)


def test_results_exceptions_crashes_and_overruns(pool):
    ok = [pool.submit(square, i) for i in range(6)]
    bad = pool.submit(fail, "no")
    dead = pool.submit(die, 7)
    slow = pool.submit(clocked_hang, 600.0, deadline_s=1.0)
    after = [pool.submit(square, i) for i in range(6, 10)]
    assert [f.result(timeout=120) for f in ok + after] == [i * i for i in range(10)]
    with pytest.raises(ValueError, match="no"):
        bad.result(timeout=60)
    with pytest.raises(WorkerCrashed, match="exited with code 7"):
        dead.result(timeout=60)
    with pytest.raises(WorkerOverran):
        slow.result(timeout=120)                 # killed about 1 s after its clock started, not in 600 s
    assert pool.replaced == 2                    # one for the dead worker, one for the killed


def test_a_deadline_counts_from_start_clock_once_the_task_calls_it(pool):
    # without start_clock the task has PREPARE_S more: a 2 s sleep under a 0.5 s deadline finishes
    assert pool.submit(hang, 2.0, deadline_s=0.5).result(timeout=60) == "woke"


def test_a_worker_killed_from_outside_fails_its_task_and_is_replaced(pool):
    pids = {pool.submit(pid).result(timeout=60) for _ in range(8)}
    fut = pool.submit(hang, 600.0)
    time.sleep(1.0)
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    with pytest.raises(WorkerCrashed, match="SIGKILL"):
        fut.result(timeout=60)
    assert pool.submit(square, 3).result(timeout=60) == 9


def test_exit_descriptions():
    assert describe_exit(3) == "exited with code 3"
    assert describe_exit(-9) == "killed by signal 9 (SIGKILL)"
    assert describe_exit(None) == "ended without an exit code"


@pytest.mark.slow
def test_a_dask_run_that_finished_keeps_its_result_when_its_worker_dies_before_it_was_fetched(monkeypatch):
    """The worker's next task may kill it (os._exit) before the driver fetched the result it holds: Dask then
    computes the finished task again, and the driver must not call that run crashed. Fetching is held off
    here (no settling from the Dask future), so the order is certain; the worker is then killed."""
    from distributed import Client, LocalCluster

    import boomsim.workers as workers

    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).parent))
    monkeypatch.setattr(workers, "_settle", lambda dfut, fut: None)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster, Client(cluster) as client:
        executor = workers.DaskExecutor(client)
        fut = executor.submit(clocked_echo, {"run_id": 7}, deadline_s=600.0)
        key = executor._held[fut][1]
        deadline = time.monotonic() + 120
        while client.get_metadata([workers._RESULTS, key], default=None) is None:
            assert time.monotonic() < deadline, "the task never finished"
            time.sleep(0.05)
        executor.overdue()                                  # sees where its clock started
        (address, worker_pid), = client.run(os.getpid).items()
        os.kill(worker_pid, signal.SIGKILL)
        while address in client.scheduler_info()["workers"]:
            assert time.monotonic() < deadline, "the killed worker never left"
            time.sleep(0.05)
        executor.overdue()
        assert fut.result(timeout=0) == {"run_id": 7}


@pytest.mark.slow
def test_dask_does_not_run_again_a_run_that_started_on_a_worker_that_died():
    """Dask runs a task again when its worker dies under it: a run that crashed its worker would crash the
    next one too. A run whose clock stands already is crashed, not run; one that left its result returns it."""
    from distributed import Client, LocalCluster

    import boomsim.workers as workers

    def task(t):
        if t["run_id"] != 3:
            raise AssertionError(f"run {t['run_id']} ran again")
        return {"run_id": 3}

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                      silence_logs=50) as cluster, Client(cluster) as client:
        client.set_metadata([workers._CLOCKS, "started"], "tcp://gone:1")
        client.set_metadata([workers._CLOCKS, "finished"], "tcp://gone:1")
        client.set_metadata([workers._RESULTS, "finished"], {"run_id": 2})
        crashed = client.submit(workers._run_and_leave_result, task, {"run_id": 1, "clock_key": "started"})
        assert isinstance(crashed.exception(timeout=60), WorkerCrashed)
        assert "tcp://gone:1" in str(crashed.exception()) and crashed.exception().exitcode is None
        assert client.submit(workers._run_and_leave_result, task,
                             {"run_id": 2, "clock_key": "finished"}).result(timeout=60) == {"run_id": 2}
        assert client.submit(workers._run_and_leave_result, task,
                             {"run_id": 3, "clock_key": "new"}).result(timeout=60) == {"run_id": 3}
        assert client.get_metadata([workers._RESULTS, "new"]) == {"run_id": 3}
