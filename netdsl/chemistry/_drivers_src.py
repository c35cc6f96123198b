"""Template of the per-network ODE drivers (backward Euler and TR-BDF2 per point, the
well-mixed extrapolation integrator); never imported by itself.

``netdsl.chemistry.drivers`` binds it to one kernel module (``netdsl.codegen.cache.bind``
prepends ``from <kernel module> import rates, jacobian, prescribe``) and loads the text through
the code cache beside the kernel module, so numba compiles the kernel calls into the drivers
and caches them (numba cannot cache functions that take kernels as arguments).
Units: c in concentration, t and dt in year. All arrays float64, C-contiguous.
"""
import numpy as np
from numba import njit

from netdsl.chemistry.damping import (MAX_HALVINGS, accept, converged, project,
                                      take_full_step, update_norm)
from netdsl.chemistry.linalg import lu_factor, lu_solve
from netdsl.chemistry.stepsize import after_acceptance, after_rejection, step_factor

_JIT = dict(cache=True, error_model="numpy")
_NOGIL = dict(_JIT, nogil=True)       # the point steps: run by several Python threads at once
# the parts of extrapolate, inlined into it by numba: as calls they measured 30 % slower
_INLINE = dict(_JIT, inline="always")


@njit(**_JIT)
def _merit(trial, rhs, a, w, r):
    """‖w (trial - rhs - a rates(trial))‖², r = rates(trial) given."""
    g = 0.0
    for k in range(trial.shape[1]):
        g += (w[k] * (trial[0, k] - rhs[k] - a * r[0, k])) ** 2
    return g


@njit(**_JIT)
def _shifted(A, a, J):
    """A = I - a J[0] (ns x ns): the matrix of an implicit stage of length a."""
    ns = A.shape[0]
    for i in range(ns):
        for j in range(ns):
            A[i, j] = -a * J[0, i, j]
        A[i, i] += 1.0


@njit(**_JIT)
def _start(x, w, c, rtol, atol):
    """x[0] = c (the Newton start) and the merit weights w = 1 / (atol + rtol |c|)."""
    for k in range(x.shape[1]):
        x[0, k] = c[k]
        w[k] = 1.0 / (atol + rtol * abs(c[k]))


@njit(**_JIT)
def _stage(x, rhs, fl, p, a, start, w, rtol, atol, max_iter, r, J, A, piv, d, trial):
    """Solve x = rhs + a rates(x) in place (x holds the initial guess) by the damped projected
    Newton of ``netdsl.chemistry.damping`` (as ``be_step``; `start` [ns], the values at the
    start of the step, says which species are kept >= 0). On return A holds the factorization
    of I - a J at the last iterate. Returns True on convergence."""
    ns = x.shape[1]
    rates(x, fl, p, r)
    g = _merit(x, rhs, a, w, r)
    full_steps = 0
    for _ in range(max_iter):
        jacobian(x, fl, p, J)
        for i in range(ns):
            d[i] = -(x[0, i] - rhs[i] - a * r[0, i])
        _shifted(A, a, J)
        if not lu_factor(A, piv):
            return False
        lu_solve(A, piv, d)
        lam, accepted, step, gt = 1.0, False, 0.0, 0.0
        for _half in range(MAX_HALVINGS + 1):
            project(x[0], d, lam, start, trial[0])
            step = update_norm(trial[0], x[0], rtol, atol)
            rates(trial, fl, p, r)
            gt = _merit(trial, rhs, a, w, r)
            accepted = accept(step <= 1.0, gt, g, lam)
            if accepted:
                break
            lam *= 0.5
        if take_full_step(accepted, lam, full_steps):
            full_steps += accepted
            lam = 1.0
            project(x[0], d, lam, start, trial[0])
            step = update_norm(trial[0], x[0], rtol, atol)
            rates(trial, fl, p, r)
            gt = _merit(trial, rhs, a, w, r)
        x[0, :] = trial[0, :]
        g = gt
        if not (g == g and g < np.inf):
            return False
        if converged(step <= 1.0, lam):
            return True
    return False


@njit(**_NOGIL)
def trbdf2_step(c0, fl0, flg, fl1, p, h, gamma, rtol, atol, max_iter, c_g, c1, est, lo, hi):
    """One TR-BDF2 step of length h per point (Bank et al. 1985; Hosea & Shampine 1996).

    Stage 1, trapezoidal rule to t + γh: c_g = c0 + (γh/2) (f(c0) + f(c_g)) with inputs fl0 at
    t and flg at t + γh. Stage 2, BDF2 on (t, t + γh, t + h):
    c1 = (c_g - (1-γ)² c0) / (γ(2-γ)) + h (1-γ)/(2-γ) f(c1) with inputs fl1. Both stages are
    backward-Euler-like solves. est [N, ns]: the embedded local error estimate
    2 k h (f0/γ - f_g/(γ(1-γ)) + f1/(1-γ)), k = (-3γ² + 4γ - 2) / (12 (2-γ)), filtered by
    (I - h (1-γ)/(2-γ) J(c1))⁻¹ so that stiff components are not overestimated.
    Points lo <= i < hi only (`netdsl.chemistry.points.over_points` shares them among
    threads). Returns -1, or the first point whose Newton iteration failed.
    """
    ns = c0.shape[1]
    x = np.empty((1, ns))
    trial = np.empty((1, ns))
    r = np.empty((1, ns))
    f0 = np.empty((1, ns))
    fg = np.empty((1, ns))
    J = np.empty((1, ns, ns))
    A = np.empty((ns, ns))
    piv = np.empty(ns, dtype=np.int64)
    d = np.empty(ns)
    w = np.empty(ns)
    rhs = np.empty(ns)
    a1 = 0.5 * gamma * h
    a2 = h * (1.0 - gamma) / (2.0 - gamma)
    b0 = (1.0 - gamma) ** 2 / (gamma * (2.0 - gamma))
    bg = 1.0 / (gamma * (2.0 - gamma))
    kc = (-3.0 * gamma ** 2 + 4.0 * gamma - 2.0) / (12.0 * (2.0 - gamma))
    for i in range(lo, hi):
        _start(x, w, c0[i], rtol, atol)
        rates(x, fl0[i:i + 1], p, f0)
        for k in range(ns):
            rhs[k] = c0[i, k] + a1 * f0[0, k]
        if not _stage(x, rhs, flg[i:i + 1], p, a1, c0[i], w, rtol, atol, max_iter,
                      r, J, A, piv, d, trial):
            return i
        rates(x, flg[i:i + 1], p, fg)
        for k in range(ns):
            c_g[i, k] = x[0, k]
            rhs[k] = bg * x[0, k] - b0 * c0[i, k]
        if not _stage(x, rhs, fl1[i:i + 1], p, a2, c0[i], w, rtol, atol, max_iter,
                      r, J, A, piv, d, trial):
            return i
        rates(x, fl1[i:i + 1], p, r)
        jacobian(x, fl1[i:i + 1], p, J)
        for a in range(ns):
            c1[i, a] = x[0, a]
            d[a] = 2.0 * kc * h * (f0[0, a] / gamma - fg[0, a] / (gamma * (1.0 - gamma))
                                   + r[0, a] / (1.0 - gamma))
        _shifted(A, a2, J)
        if lu_factor(A, piv):
            lu_solve(A, piv, d)
        for k in range(ns):
            est[i, k] = d[k]
    return -1


@njit(**_NOGIL)
def be_step(c_old, fields, p, dt, rtol, atol, max_iter, c_new, lo, hi):
    """Backward Euler c_new = c_old + dt rates(c_new) per point by damped projected Newton.

    c_old, c_new [N, ns]; fields [N, nf]. The rules of ``netdsl.chemistry.damping``: projection
    onto c >= 0 for species with c_old >= 0, halving on the merit ‖w (c - c_old - dt rates)‖²
    with w = 1 / (atol + rtol |c_old|), bounded full steps, converged when a full Newton update
    is below atol + rtol |c| in every species. Points lo <= i < hi only (as `trbdf2_step`).
    Returns -1, or the first point that failed.
    """
    ns = c_old.shape[1]
    x = np.empty((1, ns))
    trial = np.empty((1, ns))
    r = np.empty((1, ns))
    J = np.empty((1, ns, ns))
    A = np.empty((ns, ns))
    piv = np.empty(ns, dtype=np.int64)
    d = np.empty(ns)
    w = np.empty(ns)
    for i in range(lo, hi):
        _start(x, w, c_old[i], rtol, atol)
        if not _stage(x, c_old[i], fields[i:i + 1], p, dt, c_old[i], w, rtol, atol, max_iter,
                      r, J, A, piv, d, trial):
            return i
        c_new[i, :] = x[0, :]
    return -1


@njit(**_JIT)
def _rhs(y, fr, p, t, t_col, out):
    """rates at time t; with a time column, set it and re-run prescribe first."""
    if t_col >= 0:
        fr[0, t_col] = t
        prescribe(fr, p)
    rates(y, fr, p, out)


@njit(**_INLINE)
def _tableau(y, fr, p, t, H, t_col, J, A, piv, d, z, fz, T):
    """Fill the extrapolation tableau T[order, order, ns] of one macro step H from y[1, ns] at
    t with the Jacobian J[1, ns, ns] at its start: T[j, 0] is linearly implicit Euler with
    j + 1 substeps, T[j, l] its extrapolations (harmonic sequence). A, piv, d, z, fz are
    work arrays. Returns False when some I - h_j J is singular."""
    order, ns = T.shape[0], y.shape[1]
    for j in range(order):
        hj = H / (j + 1)
        for a in range(ns):          # I - hj J written out: a call to _shifted measured slower
            for b in range(ns):
                A[a, b] = -hj * J[0, a, b]
            A[a, a] += 1.0
        if not lu_factor(A, piv):
            return False
        z[0, :] = y[0, :]
        for m in range(j + 1):
            _rhs(z, fr, p, t + m * hj, t_col, fz)
            for k in range(ns):
                d[k] = hj * fz[0, k]
            lu_solve(A, piv, d)
            for k in range(ns):
                z[0, k] += d[k]
        T[j, 0, :] = z[0, :]
        for l in range(1, j + 1):
            q = (j + 1.0) / (j + 1.0 - l) - 1.0
            for k in range(ns):
                T[j, l, k] = T[j, l - 1, k] + (T[j, l - 1, k] - T[j - 1, l - 1, k]) / q
    return True


@njit(**_INLINE)
def _error(y, T, nonneg, rtol, atol):
    """(RMS of the last two diagonal tableau entries' difference weighted by atol + rtol |c|,
    whether every species that started >= 0 stays >= -atol)."""
    order, ns = T.shape[0], y.shape[1]
    err = 0.0
    ok = True
    for k in range(ns):
        new = T[order - 1, order - 1, k]
        sc = atol + rtol * max(abs(y[0, k]), abs(new))
        err += ((new - T[order - 1, order - 2, k]) / sc) ** 2
        if nonneg[k] and new < -atol:
            ok = False
    return np.sqrt(err / ns), ok


@njit(**_JIT)
def extrapolate(c0, fields_row, p, t_out, rtol, atol, order, t_col, max_steps, c_out):
    """Adaptive linearly implicit Euler extrapolation (harmonic sequence 1, 2, ..., order).

    Integrates from t_out[0] with c0[ns] and writes c at every t_out[j] into c_out[nt, ns]
    (steps end exactly on output times). The Jacobian is evaluated at each macro-step start;
    the local error estimate is the last two diagonal tableau entries, RMS-weighted by
    atol + rtol |c|. A step that leaves a species that started >= 0 below -atol is rejected;
    smaller undershoots are set to 0. Returns the number of accepted steps, or -1 on failure.
    """
    ns = c0.shape[0]
    fr = fields_row.reshape(1, -1).copy()
    y = c0.reshape(1, ns).copy()
    z, fz, d = np.empty((1, ns)), np.empty((1, ns)), np.empty(ns)
    J, A = np.empty((1, ns, ns)), np.empty((ns, ns))
    piv = np.empty(ns, dtype=np.int64)
    T = np.empty((order, order, ns))
    nonneg = c0 >= 0.0
    c_out[0, :] = c0
    t = t_out[0]
    span = t_out[-1] - t_out[0]
    h = 1e-3 * span if span > 0.0 else 0.0
    accepted = 0
    j_out = 1
    for _ in range(max_steps):
        if j_out >= t_out.shape[0]:
            return accepted
        last = t_out[j_out] - t <= h * (1.0 + 1e-12)
        H = t_out[j_out] - t if last else h
        if t_col >= 0:
            fr[0, t_col] = t
            prescribe(fr, p)
        jacobian(y, fr, p, J)
        ok = _tableau(y, fr, p, t, H, t_col, J, A, piv, d, z, fz, T)
        err = 0.0
        if ok:
            err, ok = _error(y, T, nonneg, rtol, atol)
            ok = ok and err == err and err <= 1.0
        fac = step_factor(err, order)
        if not ok:
            h = after_rejection(H, fac, t, span)
            if h == 0.0:
                return -1
            continue
        for k in range(ns):
            v = T[order - 1, order - 1, k]
            y[0, k] = 0.0 if nonneg[k] and v < 0.0 else v
        accepted += 1
        h = after_acceptance(H, h, fac, last)
        if last:
            t = t_out[j_out]
            c_out[j_out, :] = y[0, :]
            j_out += 1
        else:
            t += H
    return accepted if j_out >= t_out.shape[0] else -1
