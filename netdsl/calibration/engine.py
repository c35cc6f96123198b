"""The pyPESTO engine of ``netdsl fit``: the tasks of a multi-start optimisation or of the
profiles run as Dask tasks through ``netdsl.executor`` (or one after another in this
process), with a progress line per finished task and a failed task reported, not fatal."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from pypesto.engine import Engine
from pypesto.startpoint import LatinHypercubeStartpoints

from netdsl.errors import NetdslError
from netdsl.executor import TaskProgress


def execute_task(task) -> Any:
    """Run one pyPESTO task (in a Dask worker: the objective was rebuilt by unpickling)."""
    return task.execute()


class NetdslEngine(Engine):
    """Runs pyPESTO tasks on ``executor`` (a started ``netdsl.executor.Executor``), or one
    after another in this process when it is None.

    ``describe(task, result)`` gives a finished task's progress line and whether it went
    well; ``failed(task, error)`` the result that stands in for a task that raised (error: its
    one-line text), or raises itself when such a failure is fatal. ``what`` names the tasks in
    the progress bar; ``log`` None prints nothing."""

    def __init__(self, executor, describe: Callable, failed: Callable, what: str = "starts",
                 log=None):
        super().__init__()
        self.executor, self.describe, self.failed = executor, describe, failed
        self.what, self.log = what, log

    def execute(self, tasks: list, progress_bar: bool = None) -> list:
        """The results of ``tasks``, in their order."""
        progress = TaskProgress(len(tasks), self.what, self.log)
        results: list = [None] * len(tasks)
        for i, result, error in self._run(tasks):
            if error is not None:
                result = self.failed(tasks[i], error)
            results[i] = result
            text, ok = self.describe(tasks[i], result)
            progress.finished(text, ok)
        return results

    def _run(self, tasks: list):
        """(index, result, error) per task as it finishes."""
        if self.executor is not None:
            yield from self.executor.run(execute_task, {i: (t,) for i, t in enumerate(tasks)})
            return
        for i, task in enumerate(tasks):
            try:
                yield i, execute_task(task), None
            except Exception as err:  # noqa: BLE001 - reported as this task's failure
                yield i, None, _error_text(err)


def _error_text(err: Exception) -> str:
    """One line, as the executor reports a task's error: a NetdslError's message, else the
    exception's type and first line."""
    lines = str(err).strip().splitlines()
    text = lines[0] if lines else type(err).__name__
    return text if isinstance(err, NetdslError) else f"{type(err).__name__}: {text}"


class SeededStarts(LatinHypercubeStartpoints):
    """pyPESTO's Latin-hypercube start points (after the problem's guesses) drawn from numpy's
    generator seeded with ``seed``; the global random state is put back afterwards."""

    def __init__(self, seed: int):
        super().__init__(use_guesses=True)
        self.seed = seed

    def sample(self, n_starts: int, lb, ub, **kwargs):
        state = np.random.get_state()
        np.random.seed(self.seed)
        try:
            return super().sample(n_starts, lb, ub, **kwargs)
        finally:
            np.random.set_state(state)
