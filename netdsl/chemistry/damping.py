"""The damping rules of the chemistry's projected Newton solvers, defined once.

Used by the backward-Euler point stepper (``_drivers_src.be_step``, numba), the DOLFINx vertex
solve (``backends/dolfinx/reactions.py``, numpy over all vertices at once) and the steady-state
Newton (``netdsl.chemistry.steady.newton``). The functions are numba ``njit``: numba code calls them on one
point, numpy code calls them on arrays of points (the rules are elementwise).

One iteration from x with the Newton update d (c in concentration):

* Projection (fraction to the boundary): the trial is x + λ d, except that a species that
  started the solve >= 0 and would go below 0 moves to FLOOR x (a tenth of its value) instead,
  so every iterate stays >= 0 and a zero solution is approached geometrically.
* Halving: λ = 1, 1/2, ..., 2^-MAX_HALVINGS until a trial is accepted.
* Acceptance: the update is small, or the merit g (a residual norm; each solver says which)
  decreases sufficiently, g(trial) <= (1 - ARMIJO λ) g(x).
* Full steps (backward Euler): the full projected step λ = 1 is taken instead when no λ was
  accepted, and, the first MAX_FULL_STEPS times in one point's solve, when the accepted λ is
  below FULL_STEP_BELOW: near c = 0 a Hill term with n < 1 makes the residual sqrt-like, so
  residual damping creeps by tiny steps while the full Newton step lands next to the root (a
  bounded non-monotone step).
* Convergence: a full step (λ = 1) whose update is small. For backward Euler "small" is
  ``update_norm <= 1``: |Δc| <= atol + rtol |c| in every species.
"""

from __future__ import annotations

import numpy as np
from numba import njit

FLOOR = 0.1                 # a species that would cross 0 moves to this fraction of its value
MAX_HALVINGS = 20           # λ = 1, 1/2, ..., 2^-20
ARMIJO = 1e-4               # sufficient decrease: g(trial) <= (1 - ARMIJO λ) g(x)
FULL_STEP_BELOW = 1.0 / 16.0  # an accepted λ below this is replaced by the full step ...
MAX_FULL_STEPS = 5          # ... at most this many times in one point's solve

_JIT = dict(cache=True, error_model="numpy")


@njit(**_JIT)
def project(x, d, lam, start, trial):
    """trial[ns] = x + lam d, where a species with start >= 0 that would go below 0 goes to
    FLOOR x instead. x, d, start (the values the solve started from) [ns]; lam scalar."""
    for k in range(x.shape[0]):
        v = x[k] + lam * d[k]
        if v < 0.0 and start[k] >= 0.0:
            v = FLOOR * x[k]
        trial[k] = v


@njit(**_JIT)
def update_norm(trial, x, rtol, atol):
    """max_k |trial_k - x_k| / (atol + rtol |trial_k|): the update in units of the tolerance
    (small when <= 1). trial, x [ns]."""
    step = 0.0
    for k in range(x.shape[0]):
        step = max(step, abs(trial[k] - x[k]) / (atol + rtol * abs(trial[k])))
    return step


@njit(**_JIT)
def project_points(x, d, lam, start, rtol, atol, trial, step):
    """``project`` and ``update_norm`` for N points: x, d, start, trial out [N, ns]; lam, step
    out [N]."""
    for i in range(x.shape[0]):
        project(x[i], d[i], lam[i], start[i], trial[i])
        step[i] = update_norm(trial[i], x[i], rtol, atol)


@njit(**_JIT)
def accept(small, g_trial, g, lam):
    """A trial is accepted when its update is small or the merit decreased sufficiently,
    g_trial <= (1 - ARMIJO lam) g. Scalars or arrays [N]."""
    return np.logical_or(small, g_trial <= (1.0 - ARMIJO * lam) * g)


@njit(**_JIT)
def take_full_step(accepted, lam, full_steps):
    """Take the full step λ = 1 instead: nothing was accepted, or the accepted lam is below
    FULL_STEP_BELOW and fewer than MAX_FULL_STEPS such steps were taken. Scalars or [N]."""
    return np.logical_or(np.logical_not(accepted),
                         np.logical_and(lam < FULL_STEP_BELOW, full_steps < MAX_FULL_STEPS))


@njit(**_JIT)
def converged(small, lam):
    """A full step (lam == 1) whose update is small ends the solve. Scalars or arrays [N]."""
    return np.logical_and(small, lam == 1.0)
