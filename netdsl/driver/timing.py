"""Wall time per category and the one-line progress display of a run."""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field


@dataclass
class Timer:
    """Wall time per category (seconds)."""

    seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    @contextmanager
    def __call__(self, category: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[category] += time.perf_counter() - start


class Progress:
    """One status line on stderr: time, time steps taken (rejected ones and the smallest step
    when the error control rejected any), Newton iterations, Krylov iterations (an iterative
    linear solver), wall time."""

    def __init__(self, end: float, enabled: bool = True, unit: str = "year"):
        self.end, self.enabled, self.start = end, enabled, time.perf_counter()
        self.unit = unit            # of t: "year", or "load" for a run of mechanics alone
        self.tty = sys.stderr.isatty()

    def show(self, t: float, newton: int, steps: dict, final: bool = False,
             krylov: int | None = None) -> None:
        """`steps`: the stepper's `time_steps()` (accepted, rejected, smallest_step); `krylov`:
        the iterative linear solver's iterations so far (None: a direct solver)."""
        if not self.enabled:
            return
        width = 30
        done = int(width * t / self.end)
        line = (f"[{'#' * done}{'.' * (width - done)}] t = {t:7.3f} / {self.end:g} {self.unit}  "
                f"steps {steps['accepted']:4d}{_rejected(steps)}  Newton its {newton:4d}  "
                + ("" if krylov is None else f"Krylov its {krylov:6d}  ")
                + f"{time.perf_counter() - self.start:7.1f} s")
        if self.tty:
            sys.stderr.write("\r" + line + ("\n" if final else ""))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def _rejected(steps: dict) -> str:
    """" (+r rejected, min h)" when the error control rejected steps, else ""."""
    if not steps.get("rejected"):
        return ""
    h = steps.get("smallest_step")
    return f" (+{steps['rejected']} rejected" + (f", min {h:.3g})" if h else ")")
