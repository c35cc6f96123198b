"""Steady states of a compiled network, rates(c, row, p) = 0, for a batch of points at once.

The one steady-state solver of the package, used by ``netdsl.chemistry.equilibrium`` (one
point per value of a continuation) and ``netdsl.sensitivity`` (a chunk of samples). A point
is a state c [ns] with its input row [nf]; every function takes a batch c [n, ns], rows
[n, nf] and the parameters p [np], and each point's iteration is its own (its result does not
depend on the other points of the batch).

- ``newton``: damped projected Newton on the analytic Jacobian with the rules of
  ``netdsl.chemistry.damping`` (projection, halving, acceptance on the 2-norm of the rates).
- ``continuation``: pseudo-transient continuation, linearized backward-Euler steps of
  doubling length, to bring points from the initial state near their steady state.
- ``relax``: backward-Euler steps (the nonlinear point stepper) of doubling length, the harder
  relaxation of one point that Newton could not solve.
- ``steady_states``: continuation, then Newton, the points left over relaxed and solved one
  at a time.
"""

from __future__ import annotations

import numpy as np

from netdsl.chemistry.damping import MAX_HALVINGS, accept, converged, project_points
from netdsl.chemistry.stepper import step_points
from netdsl.errors import SolverError


def newton(compiled, c, rows, p, *, tol: float = 1e-12, max_iter: int = 60,
           least_squares: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Damped projected Newton on rates = 0 at every point; returns (c [n, ns], converged [n]).

    Projection, halving and acceptance are the rules of ``netdsl.chemistry.damping`` (species
    starting >= 0 stay >= 0). It solves f(c) = 0, not a backward-Euler step, and differs from
    ``be_step`` in: the merit is the 2-norm ‖rates‖ (not squared, unweighted); the update is
    small when |Δc| <= tol (1 + |c|) at the current iterate; when no λ is accepted the last,
    smallest one (2^-MAX_HALVINGS) is taken (no full steps). Converged when a full step's
    update is small. A singular Jacobian gives the least-squares direction (least_squares) or
    ends that point's solve unconverged at its current iterate.
    """
    x = np.array(c, dtype=np.float64)
    start = x.copy()
    done = np.zeros(x.shape[0], dtype=bool)
    failed = np.zeros(x.shape[0], dtype=bool)
    f = compiled.rates(x, rows, p)
    for _ in range(max_iter):
        live = np.flatnonzero(~done)
        if live.size == 0:
            break
        d = solve_points(compiled.jacobian(x[live], rows[live], p), -f[live], least_squares)
        singular = ~np.all(np.isfinite(d), axis=1)
        done[live[singular]] = failed[live[singular]] = True
        live, d = live[~singular], d[~singular]
        trial, ft, lam, small = _damped_step(compiled, x[live], f[live], d, rows[live],
                                             start[live], p, tol)
        x[live], f[live] = trial, ft
        bad = ~np.all(np.isfinite(trial), axis=1)
        done[live[converged(small, lam) | bad]] = True
    ok = done & ~failed & np.all(np.isfinite(x), axis=1)
    return x, ok


def _damped_step(compiled, x, f, d, rows, start, p, tol):
    """One damped Newton step of n points from x [n, ns] (rates f) along d [n, ns]: λ halved
    from 1 until a trial is accepted (the smallest λ when none is). Returns (trial [n, ns],
    its rates [n, ns], λ [n], small update [n])."""
    norm = np.sqrt(np.sum(f * f, axis=1))
    lam = np.ones(x.shape[0])
    small = np.zeros(x.shape[0], dtype=bool)
    trial, ft = x.copy(), f.copy()
    pending = np.arange(x.shape[0])
    for half in range(MAX_HALVINGS + 1):
        t, step = np.empty((pending.size, x.shape[1])), np.empty(pending.size)
        project_points(x[pending], d[pending], lam[pending], start[pending], 0.0, 1.0, t, step)
        ftp = compiled.rates(t, rows[pending], p)
        sm = np.all(np.abs(t - x[pending]) <= tol * (1 + np.abs(x[pending])), axis=1)
        ok = accept(sm, np.sqrt(np.sum(ftp * ftp, axis=1)), norm[pending], lam[pending])
        take = ok | (half == MAX_HALVINGS)      # the smallest λ is taken when none passes
        idx = pending[take]
        trial[idx], ft[idx], small[idx] = t[take], ftp[take], sm[take]
        pending = pending[~take]
        if pending.size == 0:
            break
        lam[pending] *= 0.5
    return trial, ft, lam, small


def continuation(compiled, c, rows, p, *, dt0: float = 0.1, steps: int = 40,
                 tol: float = 1e-6) -> np.ndarray:
    """Pseudo-transient continuation of every point: linearized backward-Euler steps
    (I/dt - J) d = rates, dt = dt0 2^k (year), species starting >= 0 kept >= 0 (the projection
    of ``netdsl.chemistry.damping``). A point stops when max |rates| < tol, or before a step
    that is singular or not finite. c [n, ns] (the start), rows [n, nf]; returns [n, ns]."""
    x = np.array(c, dtype=np.float64)
    start = x.copy()
    live = np.arange(x.shape[0])
    eye = np.eye(compiled.ns)
    dt = dt0
    for _ in range(steps):
        f = compiled.rates(x[live], rows[live], p)
        keep = np.max(np.abs(f), axis=1, initial=0.0) >= tol
        live, f = live[keep], f[keep]
        if live.size == 0:
            break
        d = solve_points(eye / dt - compiled.jacobian(x[live], rows[live], p), f)
        trial, step = np.empty((live.size, compiled.ns)), np.empty(live.size)
        project_points(x[live], d, np.ones(live.size), start[live], 0.0, 1.0, trial, step)
        good = np.all(np.isfinite(trial), axis=1)
        x[live[good]] = trial[good]
        live = live[good]
        dt *= 2.0
    return x


def relax(compiled, c, row, p, *, tol: float = 1e-8, dt0: float = 0.1,
          max_steps: int = 80) -> np.ndarray:
    """One point relaxed by backward-Euler steps (``step_points``) with dt doubling from dt0
    (year) until max |rates| < tol. c [ns], row [1, nf]; returns the last state [ns]
    (SolverError when a step fails)."""
    x, dt = np.array(c, dtype=np.float64)[None], dt0
    for _ in range(max_steps):
        x = step_points(compiled, x, row, p, dt)
        if np.max(np.abs(compiled.rates(x, row, p)), initial=0.0) < tol:
            break
        dt *= 2.0
    return x[0]


def steady_states(compiled, rows: np.ndarray, p: np.ndarray, *, tol: float = 1e-12,
                  max_iter: int = 60, first: int = 0) -> np.ndarray:
    """Steady states [n, ns] of n points (rows [n, nf]) from the system's initial state:
    ``continuation``, then ``newton``; a point left over is relaxed (``relax``) and solved
    alone. SolverError naming the first point (as first + its row) that does not converge."""
    init = np.array(compiled.system.initial or np.zeros(compiled.ns), dtype=np.float64)
    c = continuation(compiled, np.repeat(init[None], rows.shape[0], axis=0), rows, p)
    c, ok = newton(compiled, c, rows, p, tol=tol, max_iter=max_iter)
    for i in np.flatnonzero(~ok):        # the few left: one at a time, relaxed harder
        row = rows[i:i + 1]
        try:
            ci, good = newton(compiled, relax(compiled, init, row, p)[None], row, p,
                              least_squares=False, max_iter=50)
        except SolverError:
            good = np.zeros(1, dtype=bool)
        if not good[0]:
            raise SolverError(f"no steady state found for sample {first + i} (inputs "
                              f"{dict(zip(compiled.input_names, rows[i].tolist()))})")
        c[i] = ci[0]
    return c


def solve_points(A: np.ndarray, b: np.ndarray, least_squares: bool = False) -> np.ndarray:
    """x [n, ns] solving A [n, ns, ns] x = b [n, ns] point by point; a singular point gets the
    least-squares solution (least_squares) or NaN."""
    try:
        return np.ascontiguousarray(np.linalg.solve(A, b[..., None])[..., 0])
    except np.linalg.LinAlgError:
        out = np.empty_like(b)
        for i, (Ai, bi) in enumerate(zip(A, b)):
            try:
                out[i] = np.linalg.solve(Ai, bi)
            except np.linalg.LinAlgError:
                out[i] = (np.linalg.lstsq(Ai, bi, rcond=None)[0] if least_squares
                          else np.nan)
        return out
