"""Many runs at once on dask.distributed: one task per variant, from one machine to a cluster.

``Executor(workers=N)`` starts a ``LocalCluster`` of N worker processes with one thread each
(numba, OpenMP, OpenBLAS and MKL limited to one thread in every worker, so N variants use N
cores and do not oversubscribe); ``Executor(scheduler="tcp://host:8786")`` connects to a
running cluster (dask-jobqueue, dask-mpi, ``dask scheduler`` + ``dask worker``), giving up with
a NetdslError after ``timeout`` seconds when nobody answers.

``Executor.run(fn, tasks)`` submits ``fn(*args)`` for every ``key -> args`` of tasks and yields
``(key, result, error)`` as tasks finish (error None, or the text of what went wrong). A worker
that dies mid-task (killed, out of memory) is replaced by its nanny and the scheduler reruns
the task elsewhere; a task that kills ``allowed_failures`` + 1 workers in a row is reported
with an error instead of stopping everything. An exception raised by ``fn`` is reported as
the error of that task; the other tasks go on.
"""

from __future__ import annotations

import logging
import os
import sys
import time
import uuid
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from netdsl.errors import NetdslError

#: environment of every local worker process (set before numpy and numba are imported there)
SINGLE_THREAD_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                     "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: the part the nanny must set in this process before it spawns a worker (the BLAS libraries
#: read it when numpy loads, which a worker does on start). Not NUMBA_NUM_THREADS: numba reads
#: it at import, in the worker's first task, after the worker's own environment is set; and
#: numba in this process re-reads it at every compilation and fails if it differs from this
#: process's running thread pool
PRE_SPAWN_ENV = {k: v for k, v in SINGLE_THREAD_ENV.items() if k != "NUMBA_NUM_THREADS"}


def default_workers() -> int:
    """The usable cores of this machine (affinity mask when available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def executor_for(executor=None, **options) -> Iterator["Executor"]:
    """The executor given (left open), or a new ``Executor(**options)`` closed at the end."""
    if executor is not None:
        yield executor
        return
    own = Executor(**options)
    try:
        yield own
    finally:
        own.close()


#: the default ``log``: sys.stderr as it is when the object is made (not when this module is
#: imported: pytest and other callers replace it)
STDERR = object()


class Executor:
    """A dask.distributed client, local or remote; use as a context manager."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *,
                 timeout: float = 5.0, allowed_failures: int = 3, log=STDERR,
                 quiet: bool = False):
        if workers is not None and scheduler is not None:
            raise NetdslError("--workers and --scheduler exclude each other: the scheduler's "
                              "cluster has its own workers")
        if workers is not None and workers < 1:
            raise NetdslError(f"--workers {workers}: must be >= 1")
        self.workers, self.scheduler, self.timeout = workers, scheduler, float(timeout)
        self.allowed_failures, self.quiet = allowed_failures, quiet
        self.log = sys.stderr if log is STDERR else log
        self.client = self.cluster = None

    # ----------------------------------------------------------------------------- lifecycle
    def __enter__(self) -> "Executor":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> "Executor":
        import dask
        from distributed import Client, LocalCluster

        config = {"distributed.scheduler.allowed-failures": self.allowed_failures,
                  "distributed.comm.timeouts.connect": f"{self.timeout}s",
                  # the worker's environment, also set in the nanny before it spawns the worker
                  "distributed.nanny.pre-spawn-environ": {
                      **dask.config.get("distributed.nanny.pre-spawn-environ", default={}),
                      **PRE_SPAWN_ENV},
                  # a variant runs for minutes: keep the worker's own memory management from
                  # pausing it, the nanny still restarts a worker beyond its memory limit
                  "distributed.worker.memory.pause": False,
                  "distributed.worker.memory.spill": False,
                  "distributed.worker.memory.target": False}
        pre_spawn = config["distributed.nanny.pre-spawn-environ"]
        # the nanny sets these in this process's environment before it spawns a worker: put
        # them back on close, so that later subprocesses of this process are not affected
        self._saved_env = {k: os.environ.get(k) for k in pre_spawn}
        with dask.config.set(config):
            if self.scheduler is not None:
                where = ({"scheduler_file": self.scheduler}
                         if self.scheduler.endswith(".json") else {"address": self.scheduler})
                if "scheduler_file" in where and not os.path.isfile(self.scheduler):
                    raise NetdslError(f"--scheduler {self.scheduler}: no such scheduler file")
                try:
                    self.client = Client(**where, timeout=self.timeout, set_as_default=False)
                except (OSError, TimeoutError, ValueError, TypeError) as err:
                    raise NetdslError(f"--scheduler {self.scheduler}: no Dask scheduler "
                                      f"answered within {self.timeout:g} s "
                                      f"({type(err).__name__}: {_first_line(err)})") from None
                n = len(self.client.scheduler_info(n_workers=-1).get("workers", {}))
                self._say(f"connected to {self.scheduler} ({n} workers now); dashboard "
                          f"{self.client.dashboard_link}")
                return self
            n = self.workers or default_workers()
            self.cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.ERROR, env=dict(SINGLE_THREAD_ENV))   # in the worker
            self.client = Client(self.cluster, set_as_default=False)
        self._say(f"local Dask cluster: {n} worker processes x 1 thread; "
                  f"{self.dashboard()}")
        return self

    def close(self) -> None:
        """Disconnect; a local cluster's workers get a second to exit, then are killed (every
        result is already written: a worker only lingers in library atexit handlers)."""
        for thing, kwargs in ((self.client, {}), (self.cluster, {"timeout": 2})):
            if thing is not None:
                try:
                    thing.close(**kwargs)
                except Exception:  # noqa: BLE001 - closing must not hide the real outcome
                    pass
        self.client = self.cluster = None
        for key, value in getattr(self, "_saved_env", {}).items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        self._saved_env = {}

    def dashboard(self) -> str:
        try:
            import bokeh  # noqa: F401 - the dashboard needs it
        except ImportError:
            return "dashboard: not served (pip install bokeh to get it)"
        return f"dashboard {self.client.dashboard_link}"

    def worker_pids(self) -> dict[str, int]:
        """{worker address: process id} of the workers now connected."""
        return self.client.run(os.getpid)

    # ----------------------------------------------------------------------------- tasks
    def run(self, fn: Callable, tasks: dict[Any, tuple]) -> Iterator[tuple[Any, Any, str | None]]:
        """Yield (key, result, error) for every task as it completes (in completion order)."""
        from distributed import as_completed

        if not tasks:
            return
        if self.client is None:
            self.start()
        tag = uuid.uuid4().hex[:8]
        futures = {}
        for i, (key, args) in enumerate(tasks.items()):
            name = getattr(fn, "__name__", "task")
            fut = self.client.submit(fn, *args, key=f"netdsl-{name}-{tag}-{i}", pure=False)
            futures[fut] = key
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                key = futures[fut]
                try:
                    result = fut.result()
                except Exception as err:  # noqa: BLE001 - report, let the other tasks go on
                    yield key, None, _task_error(err)
                else:
                    yield key, result, None
                fut.release()
        finally:
            for fut in futures:     # an early stop (error, Ctrl-C) cancels what is left
                if not fut.done():
                    fut.cancel()

    def _say(self, text: str) -> None:
        if not self.quiet and self.log is not None:
            print(text, file=self.log)


def _task_error(err: BaseException) -> str:
    from distributed import KilledWorker

    if isinstance(err, KilledWorker):
        return ("the worker running it died every time it was tried (killed or out of "
                "memory)")
    if isinstance(err, NetdslError):
        return _first_line(err)
    return f"{type(err).__name__}: {_first_line(err)}"


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


class TaskProgress:
    """Progress of tasks that finish one by one (variants, samples): `finished(text)` prints
    the task's line, then a bar with done/total, the failures, the wall time so far and an
    estimate of the time left (the mean wall time per finished task so far times the tasks
    left); on a terminal the bar is one line rewritten in place below the tasks' lines.
    ``log`` None prints nothing."""

    WIDTH = 30

    def __init__(self, total: int, what: str = "variants", log=STDERR):
        self.total, self.what = total, what
        self.log = sys.stderr if log is STDERR else log
        self.done = self.failed = 0
        self.start = time.perf_counter()
        self.tty = log is not None and getattr(log, "isatty", lambda: False)()

    def finished(self, text: str | None = None, ok: bool = True) -> None:
        """One more task has finished; ``text`` is its line (name and outcome), or None for
        the bar alone (off a terminal then at every tenth of the tasks only)."""
        self.done += 1
        self.failed += not ok
        last = self.done == self.total
        if self.log is None or (text is None and not self.tty and not last
                                and self.done % max(1, self.total // 10)):
            return
        line = "" if text is None else f"  {text}\n"
        self.log.write(("\r\033[K" if self.tty else "") + line + self.bar()
                       + ("\n" if not self.tty or last else ""))
        self.log.flush()

    def bar(self) -> str:
        """``[####......] 3/8 variants (1 failed), 25 s, about 41 s left``."""
        filled = self.WIDTH * self.done // max(self.total, 1)
        elapsed = time.perf_counter() - self.start
        left = self.total - self.done
        failed = f" ({self.failed} failed)" if self.failed else ""
        eta = (f", about {_duration(elapsed / self.done * left)} left" if left and self.done
               else "")
        return (f"[{'#' * filled}{'.' * (self.WIDTH - filled)}] {self.done}/{self.total} "
                f"{self.what}{failed}, {_duration(elapsed)}{eta}")


def _duration(seconds: float) -> str:
    """'41 s', '12 min 5 s', '3 h 20 min'."""
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60} min"
