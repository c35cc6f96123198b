"""Newton's method with line search and factorization reuse, shared by the mechanics backends.

The algorithm is written once here; a backend supplies the linear algebra as a `NewtonSystem`
(numpy arrays for scikit-fem, distributed PETSc vectors for DOLFINx).

One factorization of the tangent is kept across iterations and across solves, and each
direction is the cheapest that still converges:
- ``KEPT``: a back-substitution with the kept factor (modified Newton: only residuals are
  assembled). Used first, while it reduces ‖R‖ by at least ``1/refactor_ratio`` per iteration.
- ``KRYLOV`` (when `krylov` = m > 0): the tangent at u is assembled and solved by a Krylov
  method right-preconditioned by the kept factor to `krylov_rtol` (a Newton step for the price
  of a few back-substitutions); if that takes more than m iterations the factor is too stale.
- ``FRESH``: assemble and factor the tangent at u (full Newton).
A slow kept step escalates to Krylov (to a fresh factor with `krylov` = 0), unless finishing with
kept steps is cheaper: with ρ < ``max_kept_ratio``, the ⌈log(now / target) / log(1/ρ)⌉ kept
steps still needed (for the residual or the error estimate, whichever is reached first) cost
less than a fresh factorization and one kept step after it. A factorization costs
``factor_cost`` kept steps (0: the ratio rule alone), spread over the solves a factorization
serves: divided by the number of solves the previous one was used for or the current one has
been used for so far, whichever is more, when the system keeps ``factor_stats`` across solves
(two-way runs solve every step and a fresh factor serves many of them; one-way runs solve at
output times, where the state has moved far and a factor serves one or two). Counts, not
timings, so every run (and every MPI rank) takes the same path. A stale Krylov solve or a
failed line search with a kept factor escalates to a fresh one. A Krylov solve that converges
but needs more than half its budget (> m/2 iterations, `NewtonSystem.krylov_iterations`) marks
the factor as going stale: the next direction is a fresh factorization, in this solve or, if this
one has converged, at the start of the next (every later Newton step would otherwise pay about as
many back-substitutions again). `reuse=False` factors at every iteration.
Convergence: ‖R‖ ≤ max(rtol·‖R₀‖, atol), or the error estimate ‖α Δu‖ (times ρ/(1−ρ) after a
kept or Krylov step, ρ its residual ratio) ≤ itol·‖u‖.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from netdsl.backend import SolveInfo
from netdsl.errors import SolverError

KEPT, KRYLOV, FRESH = "kept", "krylov", "fresh"


class NewtonSystem(Protocol):
    """The discrete problem R(u) = 0 as seen by `newton`; it holds the iterate u.

    ``factored`` says whether a factorization is available for reuse; `newton` clears it to
    force a refactorization.
    """

    factored: bool
    krylov_iterations: int          # iterations of the last KRYLOV direction (0 if not reported)
    factor_stats: dict              # optional, kept across solves: {"age": solves that used the
                                    # current factorization, "life": those of the previous one}

    def residual_norm(self, alpha: float) -> float:
        """‖R(u + α Δu)‖ for the last direction Δu (α = 0: at u itself; Δu = 0 before the first
        direction); ∞ if that state is inadmissible (det F ≤ 0, not finite). Keeps the trial."""

    def direction(self, kind: str) -> float | None:
        """Δu for K(u) Δu = −R(u) by `kind`: ``FRESH`` assembles and factors K at u (then sets
        ``factored``); ``KEPT`` applies the kept factorization; ``KRYLOV`` solves with the
        assembled K at u, preconditioned by the kept factorization. Returns ‖Δu‖, or None
        when a Krylov solve needs more than its iteration budget."""

    def accept(self, alpha: float) -> float:
        """Move to the last trial u ← u + α Δu (the last `residual_norm(alpha)`); return ‖u‖."""


@dataclass(frozen=True)
class NewtonOptions:
    rtol: float = 1e-10
    itol: float = 1e-9
    atol: float = 0.0
    max_iterations: int = 30
    max_line_search: int = 8
    reuse: bool = True
    refactor_ratio: float = 0.1
    krylov: int = 0                 # Krylov iterations allowed on a kept factor (0: none)
    krylov_rtol: float = 1e-6       # relative residual of a Krylov direction
    max_kept_ratio: float = 0.5     # kept steps reducing ‖R‖ by less never continue
    factor_cost: float = 30.0       # a fresh factorization's cost in kept steps (0: not used)


def newton(system: NewtonSystem, opts: NewtonOptions) -> SolveInfo:
    """Drive `system` to ‖R‖ ≤ tolerance; returns iterations, factorizations and the residual
    history (times are the caller's). Raises SolverError on an inadmissible start, a failed
    line search after a fresh factorization, or too many iterations."""
    res0 = res = system.residual_norm(0.0)
    if not np.isfinite(res):
        raise SolverError("invalid starting state (residual not finite or det F <= 0)")
    history, nfact, it = [res], 0, 0
    tol = max(opts.rtol * res0, opts.atol)
    converged = res <= tol
    kind = KEPT if opts.reuse and system.factored else FRESH
    stats = getattr(system, "factor_stats", None)
    stats = {} if stats is None else stats
    if system.factored:
        stats["age"] = stats.get("age", 0) + 1
    factor_cost = opts.factor_cost / max(1, stats.get("life", 1), stats.get("age", 1))
    while not converged:
        if it == opts.max_iterations:
            raise SolverError(f"Newton did not converge in {it} iterations "
                              f"(|R| {res0:.3e} -> {res:.3e}, tolerance {tol:.3e})")
        it += 1
        step = system.direction(kind)
        if step is None:                                         # kept factor too stale
            kind = FRESH
            step = system.direction(kind)
        nfact += kind == FRESH
        if kind == FRESH:
            if stats.get("age"):
                stats["life"] = stats["age"]
                factor_cost = opts.factor_cost / stats["life"]
            stats["age"] = 1
        alpha, res_t = _line_search(system, res, opts.max_line_search)
        if alpha is None:
            if kind != FRESH:
                system.factored, kind = False, FRESH             # stale factor: refactor
                continue
            raise SolverError(f"line search failed at Newton iteration {it} (|R| = {res:.3e}; "
                              "no shorter step reduced it with det F > 0)")
        rho = res_t / res
        norm_u = system.accept(alpha)
        res = res_t
        history.append(res)
        err = alpha * step * (1.0 if kind == FRESH else rho / (1.0 - rho))
        converged = res <= tol or err <= opts.itol * norm_u
        slow = kind == KRYLOV and 2 * getattr(system, "krylov_iterations", 0) > opts.krylov
        if (kind == KEPT and opts.refactor_ratio < rho < opts.max_kept_ratio and not converged
                and _kept_pays(rho, _over(res, tol), _over(err, opts.itol * norm_u),
                               factor_cost, opts.max_iterations - it)):
            kind = KEPT
        else:
            kind = _next_kind(kind, rho, opts)
        if slow:                                     # the kept factor is going stale
            kind = FRESH
            if converged:
                system.factored = False              # the next solve starts with a fresh one
    return SolveInfo(iterations=it, factorizations=nfact, residuals=tuple(history))


def _line_search(system: NewtonSystem, res: float, max_halvings: int
                 ) -> tuple[float | None, float]:
    """The first step α = 1, 1/2, … (at most `max_halvings` halvings) that reduces ‖R‖ below
    (1 − 1e-4 α)·res (Armijo): (α, its ‖R‖), or (None, the last trial's ‖R‖)."""
    alpha = 1.0
    for _ in range(max_halvings + 1):
        res_t = system.residual_norm(alpha)
        if np.isfinite(res_t) and res_t < (1 - 1e-4 * alpha) * res:
            return alpha, res_t
        alpha *= 0.5
    return None, res_t


def _over(value: float, tolerance: float) -> float:
    return value / tolerance if tolerance > 0 else math.inf


def _kept_pays(rho: float, residual_over_tol: float, error_over_tol: float,
               factor_cost: float, iterations_left: int) -> bool:
    """Whether the kept steps of ratio `rho` still needed (to the nearer of the two stopping
    tests, given as current value / tolerance) cost less than a factorization (`factor_cost`
    kept steps) and one kept step after it."""
    if factor_cost <= 0:
        return False
    over = min(residual_over_tol, error_over_tol)
    needed = max(1, math.ceil(math.log(max(over, 1.0)) / -math.log(rho)))
    return needed <= iterations_left - 2 and needed < factor_cost + 1


def _next_kind(kind: str, rho: float, opts: NewtonOptions) -> str:
    """The next direction after one of `kind` that reduced ‖R‖ by the ratio `rho`."""
    if not opts.reuse:
        return FRESH
    if kind == FRESH:
        return KEPT
    if kind == KEPT and rho > opts.refactor_ratio:
        return KRYLOV if opts.krylov else FRESH
    return kind
