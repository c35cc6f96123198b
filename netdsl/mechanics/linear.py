"""The linear solver of the mechanics tangent and the diffusion systems, chosen once for both
backends (`solver.linear` in a scene), and the policy of an iterative one.

- ``direct``: a sparse factorization (MKL PARDISO where it loads, else SuperLU on scikit-fem
  or MUMPS on DOLFINx).
- ``amg``: a Krylov method (CG for a symmetric matrix, GMRES under a follower pressure)
  preconditioned by aggregation algebraic multigrid with the rigid-body modes as near-null
  space (pyamg's smoothed aggregation on scikit-fem, PETSc GAMG's plain aggregation on
  DOLFINx). Its memory grows linearly with the mesh; a factorization's grows faster.
- ``auto``: direct up to `AUTO_UNKNOWNS` unknowns (`AUTO_UNKNOWNS_SLOW` when the direct solver
  is SuperLU), amg above.

An iterative solve runs to the relative residual Newton asks for (its Eisenstat–Walker
forcing term, `netdsl.mechanics.newton.forcing`), with one preconditioner kept across Newton
iterations and solves: it is rebuilt before the next solve when a solve needed more than
`REBUILD_RATIO` times the iterations per decade of residual reduction of the first solve after
the last build, and at once (and the solve repeated) when a solve does not converge.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from netdsl.errors import SolverError

CHOICES = ("auto", "direct", "amg")
# Where auto turns from direct to amg (docs/reports/scaling.md, runs to year 0.5): with PARDISO
# amg was faster on the graft from 1.4e5 unknowns, slower on the thin tube up to 3.6e5 (1.45x,
# at half the memory); 2e5 keeps the paper's sizes and every built-in mesh up to "fine" direct.
# With SuperLU the factorization is the cost from ~3e4 unknowns (the P1 diffusion's: 2.0 s at
# 28k vertices, 42 s at 109k).
AUTO_UNKNOWNS = 200_000
AUTO_UNKNOWNS_SLOW = 30_000
REBUILD_RATIO = 2.0
MAX_ITERATIONS = 1000


def resolve(choice: str, unknowns: int, fast_direct: bool) -> str:
    """"direct" or "amg" for a scene's `choice` (CHOICES) and a system of `unknowns`;
    `fast_direct`: whether the direct solver is PARDISO (or MUMPS) rather than SuperLU."""
    if choice not in CHOICES:
        raise ValueError(f"linear solver must be one of {CHOICES}, got {choice!r}")
    if choice != "auto":
        return choice
    return "direct" if unknowns <= (AUTO_UNKNOWNS if fast_direct else AUTO_UNKNOWNS_SLOW) \
        else "amg"


@dataclass
class LinearRecord:
    """What a linear solver reports: its name ("pardiso", "superlu", "mumps", "amg-cg", ...),
    whether it iterates, and running totals of Krylov iterations, preconditioner set-ups and
    their wall time (s)."""

    name: str
    iterative: bool = False
    krylov: int = 0
    setups: int = 0
    setup_time: float = 0.0

    def counts(self) -> tuple[int, float]:
        """(Krylov iterations, set-up seconds) so far."""
        return self.krylov, self.setup_time

    def since(self, counts: tuple[int, float]) -> tuple[int, float]:
        """The Krylov iterations and set-up seconds since `counts()` returned `counts`."""
        return self.krylov - counts[0], self.setup_time - counts[1]


Krylov = Callable[[Any, np.ndarray, float, int], tuple[np.ndarray, int, bool]]


class IterativeSolver:
    """K x = b by a backend's preconditioned Krylov method with the reuse policy above.

    `build(K)` makes the preconditioner of K (the backend keeps it); `krylov(K, b, rtol,
    maxiter)` solves with the kept one from x = 0 and returns (x, iterations, converged).
    """

    def __init__(self, name: str, build: Callable[[Any], None], krylov: Krylov):
        self.record = LinearRecord(name, iterative=True)
        self._build, self._krylov = build, krylov
        self._rate = None           # iterations per decade of the first solve after a build
        self._stale = True          # build before the next solve
        self._first = False         # the next solve is the first after a build

    def solve(self, K, b: np.ndarray, rtol: float) -> np.ndarray:
        """x with ‖b − K x‖ ≤ rtol·‖b‖; raises SolverError when even a fresh preconditioner
        does not get there in MAX_ITERATIONS."""
        if self._stale:
            self.build(K)
        x, its, ok = self._krylov(K, b, rtol, MAX_ITERATIONS)
        self.record.krylov += its
        if not ok and not self._first:
            self.build(K)
            x, its, ok = self._krylov(K, b, rtol, MAX_ITERATIONS)
            self.record.krylov += its
        if not ok:
            raise SolverError(f"{self.record.name}: no convergence to a relative residual of "
                              f"{rtol:.1e} in {MAX_ITERATIONS} iterations")
        rate = its / max(1.0, -math.log10(rtol))
        if self._first:
            self._rate, self._first = rate, False
        elif rate > REBUILD_RATIO * max(self._rate, 1.0):
            self._stale = True
        return x

    def direction(self, K, R: np.ndarray, rtol: float) -> tuple[np.ndarray, int]:
        """(Δu = −K⁻¹R to the relative residual `rtol`, the Krylov iterations it took): a
        Newton direction (`netdsl.mechanics.solver.Discretization.direction`)."""
        before = self.record.krylov
        du = -self.solve(K, R, rtol)
        return du, self.record.krylov - before

    def build(self, K) -> None:
        """Make the preconditioner of K now (counted and timed)."""
        t0 = time.perf_counter()
        self._build(K)
        self.record.setups += 1
        self.record.setup_time += time.perf_counter() - t0
        self._stale, self._first = False, True


@functools.cache
def single_threaded_blas() -> None:
    """Limit numpy's and scipy's OpenBLAS to one thread for the rest of the process (called by
    every linear solver): netdsl calls them only on small or vector operations, and their idle
    threads spin for milliseconds after each call, which on two cores halved the speed of each
    PARDISO back-substitution that followed (perf on graft case 2: 30 % of all samples in
    OpenBLAS's thread server; back-substitutions in a run 0.052 → 0.030 s) and, on busy
    cores, made a vector norm in a CG iteration take 10.7 ms instead of 0.009 ms. MKL's own
    threads are left alone."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:                 # a declared dependency; without it only slower
        return
    ThreadpoolController().select(internal_api="openblas").limit(limits=1)
