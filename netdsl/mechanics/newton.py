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
Globalisation: a step passes when ‖R(u + α Δu)‖ < (1 − 1e-4 α)‖R(u)‖ (Armijo, α = 1, 1/2, …).
A full Newton step (fresh factorization) that fails it, and whose half fails it too, is made
exact (``EXACT``: Krylov iterations on the tangent preconditioned by its factorization, which may
be of the symmetric part in single precision); if that still fails but is admissible it is taken
anyway under the watchdog rule (Chamberlain, Powell, Lemaréchal & Pedersen 1982, Math. Program.
Study 16): u is marked, and up to `watchdog` full Newton steps follow; as soon as ‖R‖ falls below
(1 − 1e-4) of the marked ‖R‖ the iteration goes on from there, otherwise it returns to the marked
u and takes the line search along the marked direction. (Hyperelastic Newton under a follower
load can raise ‖R‖ by orders of magnitude on a step and still converge quadratically after it.)
Convergence (`SolveInfo.stop`): ``residual`` ‖R‖ ≤ rtol·‖R₀‖ (or ``absolute``: ≤ atol, when
that is larger); ``increment``: the error estimate ‖α Δu‖ (times ρ/(1−ρ) after a kept or
Krylov step, ρ its residual ratio) ≤ itol·‖u‖; ``round-off``: a fresh full Newton step fails the
Armijo test but is itself ≤ itol·‖u‖, so ‖R‖ is at the level of rounding and u is converged;
or ‖R‖, below 1e-5·‖R₀‖, has not halved over five accepted steps (stagnation at the floor that
the solve's conditioning leaves in double precision, above a tiny atol).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from netdsl.backend import SolveInfo
from netdsl.errors import SolverError

KEPT, KRYLOV, FRESH, EXACT = "kept", "krylov", "fresh", "exact"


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

    def direction(self, kind: str, forcing: float | None = None) -> float | None:
        """Δu for K(u) Δu = −R(u) by `kind` (`forcing`: with an iterative linear solver, the
        relative residual ‖K Δu + R‖/‖R‖ it must reach, `NewtonOptions.inexact`): ``FRESH`` assembles and factors K at u (then sets
        ``factored``); ``KEPT`` applies the kept factorization; ``KRYLOV`` solves with the
        assembled K at u, preconditioned by the kept factorization; ``EXACT`` (right after a
        FRESH one, u unchanged) is that Krylov solve on the FRESH tangent with `refine`
        iterations, so that a factorization that is not exact (single precision, the
        symmetric part) still gives the Newton step. Returns ‖Δu‖, or None when a Krylov solve
        needs more than its iteration budget (Δu is then unchanged)."""

    def accept(self, alpha: float) -> float:
        """Move to the last trial u ← u + α Δu (the last `residual_norm(alpha)`); return ‖u‖."""

    def mark(self) -> float:
        """Remember u, R(u) and the last direction Δu (the watchdog's return point); return
        ‖u‖."""

    def revert(self) -> None:
        """Return to the marked u, R(u) and Δu (`residual_norm(α)` then tries u + α Δu)."""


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
    watchdog: int = 5               # full Newton steps tried after one that raises ‖R‖ (0: none)
    refine: int = 20                # Krylov iterations that make such a step exact (0: none)
    inexact: bool = False           # iterative linear solves to the forcing term `forcing`
    forcing_max: float = 0.1        # the loosest relative residual of an inexact solve


STALL, STALL_DROP = 5, 1e-5     # the round-off stop of a stagnating residual (`_stalled`)
EXACT_FORCING = 1e-8            # the relative residual of an inexact solve's EXACT direction


def forcing(res: float, previous: float | None, eta: float | None, tol: float,
            eta_max: float) -> float:
    """The Eisenstat–Walker forcing term (1996, SIAM J. Sci. Comput. 17, choice 2, γ = 0.9,
    α = 2) of an inexact Newton direction at ‖R‖ = `res`: η = γ (res/previous)², kept
    ≥ γ η_prev² while that exceeds 0.1 (no sudden tightening), ≤ `eta_max`, and ≥ ½ tol/res
    (no solve below the Newton tolerance `tol`); `eta_max` for the first direction."""
    if previous is None or eta is None:
        return eta_max
    value = 0.9 * (res / previous) ** 2
    if 0.9 * eta ** 2 > 0.1:
        value = max(value, 0.9 * eta ** 2)
    return min(eta_max, max(value, 0.5 * tol / res))


def newton(system: NewtonSystem, opts: NewtonOptions) -> SolveInfo:
    """Drive `system` to ‖R‖ ≤ tolerance; returns iterations, factorizations, the residual
    history and the test that stopped it (times are the caller's). Raises SolverError on an
    inadmissible start, a failed line search after a fresh factorization, or too many
    iterations."""
    return _Newton(system, opts).run()


class _Newton:
    """The state of one `newton` solve: iterate count, tolerance, direction kind, watchdog."""

    def __init__(self, system: NewtonSystem, opts: NewtonOptions):
        self.system, self.opts = system, opts
        self.res0 = self.res = system.residual_norm(0.0)
        if not np.isfinite(self.res):
            raise SolverError("invalid starting state (residual not finite or det F <= 0)")
        self.history, self.nfact, self.it = [self.res], 0, 0
        self.tol = max(opts.rtol * self.res0, opts.atol)
        self.stop = self._residual_stop() if self.res <= self.tol else None
        self.kind = KEPT if opts.reuse and system.factored else FRESH
        stats = getattr(system, "factor_stats", None)
        self.stats = {} if stats is None else stats
        if system.factored:
            self.stats["age"] = self.stats.get("age", 0) + 1
        self.factor_cost = opts.factor_cost / max(1, self.stats.get("life", 1),
                                                  self.stats.get("age", 1))
        self.watch = None           # [marked ‖R‖, full steps left, marked ‖Δu‖] (watchdog)
        self.watched = self.reverted = 0
        self.eta = None             # the last forcing term (inexact solves)

    def run(self) -> SolveInfo:
        while self.stop is None:
            if self.it == self.opts.max_iterations:
                raise SolverError(self._failed(f"Newton did not converge in {self.it} "
                                               f"iterations (|R| {self.res0:.3e} -> "
                                               f"{self.res:.3e}, tolerance {self.tol:.3e})"))
            self.it += 1
            step = self._direction()
            if self.watch is not None:
                self._watched_step(step)
            else:
                self._searched_step(step)
        return SolveInfo(iterations=self.it, factorizations=self.nfact,
                         residuals=tuple(self.history), stop=self.stop)

    def _residual_stop(self) -> str:
        return "residual" if self.opts.rtol * self.res0 >= self.opts.atol else "absolute"

    def _direction(self) -> float:
        """‖Δu‖ of the next direction (a fresh factorization when a Krylov one runs out)."""
        eta = self._forcing()
        step = self.system.direction(self.kind, eta)
        if step is None:                                         # kept factor too stale
            self.kind = FRESH
            step = self.system.direction(self.kind, eta)
        self.nfact += self.kind == FRESH
        if self.kind == FRESH:
            if self.stats.get("age"):
                self.stats["life"] = self.stats["age"]
                self.factor_cost = self.opts.factor_cost / self.stats["life"]
            self.stats["age"] = 1
        return step

    def _searched_step(self, step: float) -> None:
        """The full step if it passes the Armijo test; else, after a fresh factorization, a
        round-off stop (‖Δu‖ ≤ itol·‖u‖), the half step if it passes, the EXACT full step if
        it passes, or the watchdog's tentative full step (admissible); else the line search
        (a kept factor that fails it is refreshed)."""
        system, opts = self.system, self.opts
        res_t, tried = system.residual_norm(1.0), 1.0
        if _armijo(res_t, self.res, 1.0):
            self._accept(1.0, res_t, step)
            return
        if self.kind == FRESH:
            if step <= opts.itol * system.mark():
                self.stop = "round-off"
                return
            if opts.max_line_search:
                res_h, tried = system.residual_norm(0.5), 0.5
                if _armijo(res_h, self.res, 0.5):
                    self._accept(0.5, res_h, step)
                    return
            exact = self._exact()
            if exact is not None:
                step, res_t, tried = exact, system.residual_norm(1.0), 1.0
                system.mark()
                if _armijo(res_t, self.res, 1.0):
                    self._accept(1.0, res_t, step)
                    return
            if opts.watchdog and np.isfinite(res_t):
                self.watch, self.watched = [self.res, opts.watchdog, step], self.watched + 1
                self._accept(1.0, res_t, step)
                self.kind = FRESH
                return
        alpha, res_t = _line_search(system, self.res, opts.max_line_search, tried)
        if alpha is not None:
            self._accept(alpha, res_t, step)
            return
        if self.kind != FRESH:
            system.factored, self.kind = False, FRESH            # stale factor: refactor
            return
        raise SolverError(self._failed(f"line search failed at Newton iteration {self.it} "
                                       f"(|R| = {self.res:.3e}; no shorter step reduced it "
                                       "with det F > 0)"))

    def _watched_step(self, step: float) -> None:
        """A full Newton step of the watchdog: it ends when ‖R‖ falls below (1 − 1e-4) of the
        marked ‖R‖; after `watchdog` steps without that (or an inadmissible one) the iterate
        returns to the marked point and takes the line search along its direction."""
        exact = self._exact()
        step = step if exact is None else exact
        res_t = self.system.residual_norm(1.0)
        if np.isfinite(res_t):
            self._accept(1.0, res_t, step)
            if self.stop is not None or res_t < (1 - 1e-4) * self.watch[0]:
                self.watch = None
                return
            self.watch[1] -= 1
            if self.watch[1] > 0:
                self.kind = FRESH
                return
        res, _, step = self.watch
        self.watch, self.reverted = None, self.reverted + 1
        self.system.revert()
        self.res, self.kind = res, FRESH
        self.history.append(res)
        alpha, res_t = _line_search(self.system, res, self.opts.max_line_search)
        if alpha is None:
            raise SolverError(self._failed(f"line search failed at Newton iteration {self.it} "
                                           f"(|R| = {res:.3e}; no shorter step reduced it "
                                           "with det F > 0)"))
        self._accept(alpha, res_t, step)
        self.kind = FRESH               # the kept factorization belongs to the undone steps

    def _stalled(self) -> bool:
        """Whether ‖R‖, already below STALL_DROP·‖R₀‖, has not halved its best value over the
        last STALL accepted steps: it is at the floor that rounding leaves (the solve's
        conditioning times the double-precision unit), which no further step can lower."""
        h = self.history
        return (len(h) > STALL and h[-1] <= STALL_DROP * self.res0
                and min(h[-STALL:]) > 0.5 * min(h[:-STALL]))

    def _exact(self) -> float | None:
        """‖Δu‖ of the EXACT direction after a FRESH one, or None (not refined)."""
        if not self.opts.refine:
            return None
        return self.system.direction(EXACT, EXACT_FORCING if self.opts.inexact else None)

    def _forcing(self) -> float | None:
        """The forcing term of the next direction (`forcing`), None for exact solves."""
        if not self.opts.inexact:
            return None
        previous = self.history[-2] if len(self.history) > 1 else None
        self.eta = forcing(self.res, previous, self.eta, self.tol, self.opts.forcing_max)
        return self.eta

    def _accept(self, alpha: float, res_t: float, step: float) -> None:
        """Move to the trial at α; test convergence; choose the next direction's kind."""
        opts, kind = self.opts, self.kind
        rho = res_t / self.res
        norm_u = self.system.accept(alpha)
        self.res = res_t
        self.history.append(res_t)
        err = alpha * step * (1.0 if kind == FRESH else rho / (1.0 - rho))
        if res_t <= self.tol:
            self.stop = self._residual_stop()
        elif err <= opts.itol * norm_u:
            self.stop = "increment"
        elif self._stalled():
            self.stop = "round-off"
        converged = self.stop is not None
        slow = kind == KRYLOV and 2 * getattr(self.system, "krylov_iterations", 0) > opts.krylov
        if (kind == KEPT and opts.refactor_ratio < rho < opts.max_kept_ratio and not converged
                and _kept_pays(rho, _over(res_t, self.tol), _over(err, opts.itol * norm_u),
                               self.factor_cost, opts.max_iterations - self.it)):
            self.kind = KEPT
        else:
            self.kind = _next_kind(kind, rho, opts)
        if slow:                                     # the kept factor is going stale
            self.kind = FRESH
            if converged:
                self.system.factored = False         # the next solve starts with a fresh one

    def _failed(self, message: str) -> str:
        """`message` with what the watchdog tried, if it ran."""
        if not self.watched:
            return message
        return (f"{message}; the watchdog tried full Newton steps with rising |R| "
                f"{self.watched} time(s) and undid {self.reverted}")


def _armijo(res_t: float, res: float, alpha: float) -> bool:
    """Whether a trial of ‖R‖ `res_t` at step α passes the sufficient decrease test."""
    return bool(np.isfinite(res_t)) and res_t < (1 - 1e-4 * alpha) * res


def _line_search(system: NewtonSystem, res: float, max_halvings: int, tried: float = 1.0
                 ) -> tuple[float | None, float]:
    """The first step α = tried/2, tried/4, … ≥ 2^-max_halvings (α = `tried` and longer steps
    failed already) that passes the Armijo test from `res`: (α, its ‖R‖), or (None, the last
    trial's ‖R‖)."""
    alpha, res_t = tried, math.inf
    while alpha > 0.5 ** max_halvings:
        alpha *= 0.5
        res_t = system.residual_norm(alpha)
        if _armijo(res_t, res, alpha):
            return alpha, res_t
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
