"""TR-BDF2 for many independent points: a second-order, L-stable one-step scheme with an
embedded error estimate (docs/theory.md §8; Bank et al. 1985, Hosea & Shampine 1996).

Each step is a trapezoidal stage to t + γh followed by a BDF2 stage to t + h, γ = 2 - √2, so
both implicit stages are backward-Euler-like solves with a modified right-hand side on the
analytic Jacobian (``trbdf2_step`` of the per-network drivers, `netdsl.chemistry.drivers`,
whose stages share the damped Newton of ``be_step``). The step controller of
`Controller` turns the estimate into the next step size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from netdsl.chemistry.drivers import drivers
from netdsl.chemistry.points import over_points
from netdsl.codegen import CompiledSystem
from netdsl.errors import SolverError

GAMMA = 2.0 - math.sqrt(2.0)
def trbdf2_points(compiled: CompiledSystem, c0, fields0, fields_g, fields1, p, h: float, *,
                  rtol: float = 1e-10, atol: float = 1e-12, max_iter: int = 50):
    """One TR-BDF2 step of length h (year) at every point.

    c0 [N, ns]; fields0, fields_g, fields1 [N, nf]: the input columns (prescribed columns
    filled) at t, t + γh and t + h. Returns (c_g, c1, est): the stage value at t + γh, the
    solution at t + h and the filtered local error estimate [N, ns]. rtol/atol are the Newton
    tolerances of each stage. Raises SolverError naming the first point that failed.
    """
    c0 = np.ascontiguousarray(c0, dtype=np.float64)
    n, nf = c0.shape[0], compiled.nf
    f0, fg, f1 = (np.ascontiguousarray(f, dtype=np.float64).reshape(n, nf)
                  for f in (fields0, fields_g, fields1))
    p = compiled.p_default if p is None else np.ascontiguousarray(p, dtype=np.float64)
    c_g, c1, est = np.empty_like(c0), np.empty_like(c0), np.empty_like(c0)
    failed = over_points(drivers(compiled).trbdf2_step, n, c0, f0, fg, f1, p, float(h), GAMMA,
                         rtol, atol, max_iter, c_g, c1, est)
    if failed >= 0:
        raise SolverError(f"TR-BDF2 Newton did not converge at point {failed} (h = {h:g} year, "
                          f"c = {c0[failed].tolist()}, inputs = {f1[failed].tolist()}) after "
                          f"{max_iter} iterations")
    return c_g, c1, est


def error_norm(est: np.ndarray, c0: np.ndarray, c1: np.ndarray, rtol: float,
               atol: float) -> float:
    """max over points and species of |est| / (atol + rtol max(|c0|, |c1|)) (≤ 1: accept)."""
    if est.size == 0:
        return 0.0
    scale = atol + rtol * np.maximum(np.abs(c0), np.abs(c1))
    return float(np.max(np.abs(est) / scale))


@dataclass
class Controller:
    """Step-size control for a local error estimate of order 3 (a second-order scheme):
    h_new = h · clip(safety · err^(-1/3), 0.2, 4), never above `h_max`; after a rejection the
    next step does not grow. Counts accepted and rejected steps and the smallest accepted
    step."""

    h_max: float
    safety: float = 0.9
    accepted: int = 0
    rejected: int = 0
    h_min: float = math.inf
    h: float = 0.0
    _just_rejected: bool = False

    def first(self) -> float:
        if not self.h > 0:
            self.h = self.h_max
        return min(self.h, self.h_max)

    def factor(self, err: float) -> float:
        if not math.isfinite(err):
            return 0.2
        return min(4.0, max(0.2, self.safety * max(err, 1e-10) ** (-1.0 / 3.0)))

    def accept(self, h: float, err: float) -> None:
        self.accepted += 1
        self.h_min = min(self.h_min, h)
        fac = self.factor(err)
        if self._just_rejected:
            fac = min(fac, 1.0)
        self.h = min(self.h_max, h * fac)
        self._just_rejected = False

    def reject(self, h: float, err: float) -> float:
        self.rejected += 1
        self._just_rejected = True
        self.h = h * min(0.5, self.factor(err))
        return self.h

    def state(self) -> tuple[float, float, float, float, float]:
        """(h, accepted, rejected, h_min, 1.0 if the last step was rejected else 0.0): what
        `restore` continues from (checkpoints)."""
        return (self.h, self.accepted, self.rejected, self.h_min, float(self._just_rejected))

    def restore(self, h: float, accepted: float, rejected: float, h_min: float,
                just_rejected: float) -> None:
        """Continue from a `state()`."""
        self.h, self.accepted, self.rejected, self.h_min = h, int(accepted), int(rejected), h_min
        self._just_rejected = bool(just_rejected)

    def report(self) -> dict:
        return {"accepted": self.accepted, "rejected": self.rejected,
                "smallest_step": self.h_min if self.accepted else None}
