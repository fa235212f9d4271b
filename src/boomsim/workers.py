"""Worker processes that outlive what their tasks do: the sweep's local pool, and its Dask executor.

`concurrent.futures.ProcessPoolExecutor` marks the whole pool broken when one worker dies, so one user
controller that calls `os._exit` (or one worker killed by hand) would lose every run in flight. Here each
worker holds one task at a time, and the pool watches each worker's process:

- a worker that dies fails only the task it held (`WorkerCrashed`, with its exit code or signal) and is
  replaced by a fresh one;
- a task that overruns its deadline has its worker killed (`WorkerOverran`) and replaced: a wall-time limit
  that holds whatever the task does (sleeping forever, a busy loop in C);
- workers end with the driver: each watches its parent process and exits when it is gone (a `kill -9` of the
  driver leaves nothing running).

A task's deadline counts from `start_clock()`, which the task calls in the worker once its own preparation
(imports, numba compilation) is done; before that it has `PREPARE_S` more.

On a Dask cluster (`DaskExecutor`) the same deadline holds: the task tells the scheduler where and when its
clock started, and a task past its deadline is cancelled and its worker restarted by its nanny. A task whose
worker leaves the cluster while it runs fails with `WorkerCrashed` (Dask would run it again elsewhere, and a
task that kills its worker would take down one after another). Each task also leaves its result with the
scheduler, so a finished task whose worker dies before the driver fetched the result is no crash.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import multiprocessing
import multiprocessing.connection as mpc
import os
import signal
import threading
import time
import uuid

#: seconds a task may take before it calls start_clock() (a cold numba cache compiles for minutes)
PREPARE_S = 1200.0

_CONN = None          # in a worker: its end of the pipe to the pool (start_clock writes to it)


class WorkerCrashed(Exception):
    """The worker process running a task died before the task returned."""

    def __init__(self, exitcode: int | None, detail: str = ""):
        self.exitcode = exitcode
        super().__init__(detail or describe_exit(exitcode))

    def __reduce__(self):                  # raised in a Dask worker, it travels back pickled
        return WorkerCrashed, (self.exitcode, str(self))


def left_the_cluster(address: str) -> WorkerCrashed:
    """A Dask run whose worker (at `address`) died under it: a crashed run, as on the local pool."""
    return WorkerCrashed(None, f"(Dask worker {address}) left the cluster while running it")


class WorkerOverran(Exception):
    """A task ran past its deadline; its worker was killed."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        super().__init__(f"still running {seconds:.0f} s after it started; its worker was stopped")


def describe_exit(exitcode: int | None) -> str:
    """'exited with code 3', 'killed by signal 9 (SIGKILL)', from a multiprocessing exit code."""
    if exitcode is None:
        return "ended without an exit code"
    if exitcode < 0:
        try:
            name = f" ({signal.Signals(-exitcode).name})"
        except ValueError:
            name = ""
        return f"killed by signal {-exitcode}{name}"
    return f"exited with code {exitcode}"


def start_clock(key: str | None = None) -> None:
    """In a worker: the task's preparation is done, its deadline counts from now. In a pool worker the pool
    hears it; in a Dask worker (with the task's `key`), the scheduler holds it for the driver; else nothing."""
    if _CONN is not None:
        _CONN.send(("clock", None))
        return
    if key is None:
        return
    try:
        from distributed import get_client, get_worker
        address = get_worker().address
    except (ImportError, ValueError):      # not in a Dask worker
        return
    get_client().set_metadata([_CLOCKS, key], address)


_CLOCKS = "boomsim-clock"
_RESULTS = "boomsim-result"


def _run_and_leave_result(fn, task: dict):
    """In a Dask worker: run the task, and leave its (small) result with the scheduler as well. A result lives
    on the worker that computed it until the driver fetches it; the worker's next task may kill the process
    first (a user controller calling os._exit), and Dask would then run the finished task again elsewhere,
    which the driver would see as a run whose worker died under it.

    Dask runs a task again when its worker dies under it; a run that started before (its clock is with the
    scheduler: a task starts it before it can return, as sweep.execute does) is not run twice: what it left
    is its result, else it crashed its worker, and run again it would take down one worker after another
    before the driver's next poll cancels it."""
    try:
        from distributed import get_client
        client = get_client()
    except (ImportError, ValueError):      # not in a Dask worker (a test calling it directly)
        return fn(task)
    key = task["clock_key"]
    started = client.get_metadata([_CLOCKS, key], default=None)
    if started is not None:              # one round trip at a first attempt: a result comes after the clock
        done = client.get_metadata([_RESULTS, key], default=None)
        if done is not None:
            return done
        raise left_the_cluster(started)
    result = fn(task)
    client.set_metadata([_RESULTS, key], result)
    return result


def _watch_parent() -> None:
    parent = multiprocessing.parent_process()
    if parent is None:
        return
    mpc.wait([parent.sentinel])
    os._exit(1)                        # the driver is gone: nobody will read this worker's result


def _worker_main(conn, initializer) -> None:
    global _CONN
    _CONN = conn
    threading.Thread(target=_watch_parent, daemon=True).start()
    if initializer is not None:
        initializer()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, args, kwargs = msg
        try:
            reply = ("ok", fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001  (the task's own failure goes back to the driver)
            reply = ("error", exc)
        try:
            conn.send(reply)
        except Exception as exc:      # an unpicklable result or exception: say so instead
            conn.send(("error", RuntimeError(f"the task's {reply[0]} could not be sent back: {exc}")))


class _Task:
    """A task a worker holds: its future, its deadline [s] (None: none) and when its clock started."""

    def __init__(self, fut: cf.Future, deadline: float | None):
        self.fut, self.deadline = fut, deadline
        self.t0, self.clocked = time.monotonic(), False

    def start_clock(self) -> None:
        self.t0, self.clocked = time.monotonic(), True

    def due(self) -> float | None:
        """When it overruns (time.monotonic), PREPARE_S later while its clock has not started."""
        if self.deadline is None:
            return None
        return self.t0 + self.deadline + (0.0 if self.clocked else PREPARE_S)


class _Worker:
    def __init__(self, ctx, initializer):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, initializer), daemon=True)
        self.proc.start()
        child.close()
        self.task: _Task | None = None


class WorkerPool(cf.Executor):
    """`n` spawned worker processes; `submit(fn, *args, deadline_s=None, **kwargs)` as a concurrent.futures
    Executor. A future fails with WorkerCrashed or WorkerOverran when its worker died or overran."""

    def __init__(self, n: int, initializer=None):
        # spawn: fresh interpreters, like a cluster's workers (fork would copy LLVM and MuJoCo state mid-flight)
        self._ctx = multiprocessing.get_context("spawn")
        self._initializer = initializer
        self._queue: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._closing = False
        self._workers = [_Worker(self._ctx, initializer) for _ in range(n)]
        self.replaced = 0              # workers started to replace dead or killed ones
        self._thread = threading.Thread(target=self._manage, name="boomsim-pool", daemon=True)
        self._thread.start()

    def submit(self, fn, /, *args, deadline_s: float | None = None, **kwargs) -> cf.Future:
        fut: cf.Future = cf.Future()
        with self._lock:
            if self._closing:
                raise RuntimeError("cannot submit to a pool that is shutting down")
            self._queue.append((fut, fn, args, kwargs, deadline_s))
        self._wake_w.send(None)
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._closing = True
            if cancel_futures:
                while self._queue:
                    self._queue.popleft()[0].cancel()
        self._wake_w.send(None)
        if wait:
            self._thread.join()

    def _manage(self) -> None:
        while True:
            with self._lock:
                closing = self._closing
                for w in self._workers:
                    while w.task is None and self._queue:
                        fut, fn, args, kwargs, deadline = self._queue.popleft()
                        if fut.set_running_or_notify_cancel():
                            w.conn.send((fn, args, kwargs))
                            w.task = _Task(fut, deadline)
                if closing and not self._queue and all(w.task is None for w in self._workers):
                    break
            dues = [d for d in (w.task.due() for w in self._workers if w.task is not None) if d is not None]
            handles = [self._wake_r] + [w.conn for w in self._workers] + [w.proc.sentinel for w in self._workers]
            ready = mpc.wait(handles, timeout=max(0.0, min(dues) - time.monotonic()) if dues else None)
            if self._wake_r in ready:
                while self._wake_r.poll():
                    self._wake_r.recv()
            self._workers = [w for w in (self._check(w, ready) for w in self._workers) if w is not None]
        self._stop_workers()

    def _check(self, w: _Worker, ready) -> _Worker | None:
        """A worker after what `ready` says of it: its result delivered, or replaced if it died or overran
        (None: it died while the pool shuts down, with nothing left to run)."""
        dead = not w.proc.is_alive()
        if w.conn in ready:
            try:
                kind, value = w.conn.recv()
            except (EOFError, OSError):
                kind, value, dead = "dead", None, True
            if kind == "clock" and w.task is not None:
                w.task.start_clock()
            elif kind in ("ok", "error") and w.task is not None:
                fut = w.task.fut
                w.task = None
                fut.set_result(value) if kind == "ok" else fut.set_exception(value)
        # a lost worker is replaced before its task's future fails: whoever waits on it finds the pool whole
        if dead:
            w.proc.join(timeout=5)
            replacement = self._replace(w)
            if w.task is not None:
                w.task.fut.set_exception(WorkerCrashed(w.proc.exitcode))
            return replacement
        due = w.task.due() if w.task is not None else None
        if due is not None and time.monotonic() > due:
            elapsed = time.monotonic() - w.task.t0
            w.proc.kill()
            w.proc.join(timeout=5)
            replacement = self._replace(w)
            w.task.fut.set_exception(WorkerOverran(elapsed))
            return replacement
        return w

    def _replace(self, w: _Worker) -> _Worker | None:
        w.conn.close()
        with self._lock:
            if self._closing and not self._queue:
                return None
        self.replaced += 1
        return _Worker(self._ctx, self._initializer)

    def _stop_workers(self) -> None:
        for w in self._workers:
            try:
                w.conn.send(None)
            except OSError:
                pass
        for w in self._workers:
            w.proc.join(timeout=10)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()
            w.conn.close()
        self._workers = []

    def kill(self) -> None:
        """Stop every worker now (the driver was interrupted): what they hold is lost."""
        with self._lock:
            self._closing = True
            while self._queue:
                self._queue.popleft()[0].cancel()
            for w in self._workers:
                if w.proc.is_alive():
                    w.proc.kill()
        self._wake_w.send(None)


class DaskExecutor(cf.Executor):
    """Tasks on a Dask cluster with hard deadlines: `submit(fn, task, deadline_s=None)` (task: a dict, to
    which the clock's key is added as task["clock_key"]); `overdue()`, called by the driver every few
    seconds, cancels what overran and restarts its worker."""

    POLL_S = 2.0

    def __init__(self, client):
        self.client = client
        self._held: dict[cf.Future, list] = {}     # future -> [dask future, key, deadline, clock start, worker]

    def submit(self, fn, task, deadline_s: float | None = None) -> cf.Future:
        key = uuid.uuid4().hex
        dfut = self.client.submit(_run_and_leave_result, fn, {**task, "clock_key": key}, pure=False)
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        dfut.add_done_callback(lambda f: _settle(f, fut))
        self._held[fut] = [dfut, key, deadline_s, None, None]
        return fut

    def overdue(self) -> None:
        now = time.monotonic()
        alive = None
        for fut, held in list(self._held.items()):
            dfut, key, deadline, t0, address = held
            if fut.done():
                del self._held[fut]
                self.client.set_metadata([_RESULTS, key], None)     # the scheduler holds no more than in flight
                continue
            if deadline is None:
                continue
            if t0 is None:
                address = self.client.get_metadata([_CLOCKS, key], default=None)
                if address is not None:
                    held[3], held[4] = now, address
                continue
            if alive is None:
                alive = set(self.client.scheduler_info().get("workers", {}))
            dead = address not in alive
            if not dead and now - t0 <= deadline:
                continue
            del self._held[fut]
            # asked only here, not of every run at every poll (a round trip to the scheduler each)
            done = self.client.get_metadata([_RESULTS, key], default=None)
            if done is not None:
                # it finished, but its result has not come from Dask: the worker holding it died before this
                # process fetched it (the next run on it killed it), and Dask runs the task again elsewhere,
                # queued behind other runs maybe, past its deadline. The result it left with the scheduler is
                # the run's
                _set(fut, result=done)
                self.client.set_metadata([_RESULTS, key], None)
                dfut.cancel()
            elif dead:
                # the worker died under it (Dask would run it again elsewhere, and again: a run that kills its
                # worker would take down one after another): a crashed run, as on the local pool
                _set(fut, exc=left_the_cluster(address))
                dfut.cancel()
            else:
                _set(fut, exc=WorkerOverran(now - t0))      # before the cancel's own callback settles it
                dfut.cancel()
                # the thread running it cannot be stopped: its process can, by its nanny. In a thread of its
                # own: the call waits for the worker to come back (up to 40 s), and the other runs' deadlines
                # and results are not to wait with it
                threading.Thread(target=self._restart, args=(address,), daemon=True).start()

    def _restart(self, address: str) -> None:
        try:
            self.client.restart_workers([address], raise_for_error=False)
        except Exception:                         # noqa: BLE001  (no nanny: the worker stays busy; closed)
            pass

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if cancel_futures:
            for held in self._held.values():
                held[0].cancel()
        self._held.clear()


def _settle(dfut, fut: cf.Future) -> None:
    try:
        if dfut.status == "finished":
            _set(fut, result=dfut.result())
        elif dfut.status == "cancelled":
            _set(fut, exc=cf.CancelledError())
        else:
            _set(fut, exc=dfut.exception())
    except BaseException as exc:  # noqa: BLE001  (cancelled or lost while its result was fetched)
        _set(fut, exc=exc)


def _set(fut: cf.Future, result=None, exc: BaseException | None = None) -> None:
    try:
        fut.set_exception(exc) if exc is not None else fut.set_result(result)
    except cf.InvalidStateError:          # settled already (an overrun the driver gave up on)
        pass
