"""Template of the per-network forward-sensitivity driver (the well-mixed extrapolation
integrator of ``_drivers_src.py`` carried over to y = [c, S]); never imported by itself.

``netdsl.chemistry.forward`` binds it to one kernel module (``netdsl.codegen.cache.bind``
prepends ``from <kernel module> import rates, jacobian, prescribe, d_params, d_inputs``) and
loads it through the code cache beside the kernel module, as ``netdsl.chemistry.drivers``.
y is flat [ns (1 + nd)]: c, then S[:, 0], ..., S[:, nd - 1]. Units: c in concentration, t in
year. All arrays float64, C-contiguous.
"""
import numpy as np
from numba import njit

from netdsl.chemistry.linalg import lu_factor, lu_solve

_JIT = dict(cache=True, error_model="numpy")
_INLINE = dict(_JIT, inline="always")


@njit(**_JIT)
def _slopes(y, fr, p, t, t_col, pcols, icols, x, r, J, dp, dx, g):
    """g = [f(c), J(c) S + ∂f/∂θ] at time t (with a time column: set, prescribe re-run).
    x [1, ns], r [1, ns], J [1, ns, ns], dp [1, ns, np], dx [1, ns, nf] are work arrays."""
    ns = x.shape[1]
    kp = pcols.shape[0]
    nd = kp + icols.shape[0]
    if t_col >= 0:
        fr[0, t_col] = t
        prescribe(fr, p)
    x[0, :] = y[:ns]
    rates(x, fr, p, r)
    g[:ns] = r[0, :]
    if nd == 0:
        return
    jacobian(x, fr, p, J)
    if kp > 0:
        d_params(x, fr, p, dp)
    if nd > kp:
        d_inputs(x, fr, p, dx)
    for d in range(nd):
        off = ns * (1 + d)
        for a in range(ns):
            s = dp[0, a, pcols[d]] if d < kp else dx[0, a, icols[d - kp]]
            for b in range(ns):
                s += J[0, a, b] * y[off + b]
            g[off + a] = s


@njit(**_INLINE)
def _tableau(y, fr, p, t, H, t_col, pcols, icols, J0, A, piv, work, T):
    """Fill the extrapolation tableau T[order, order, n] of one macro step H from y [n] at t
    with the Jacobian J0 [1, ns, ns] at its start: T[j, 0] is linearly implicit Euler with
    j + 1 substeps, the one matrix I - h_j J0 for c and every column of S (the sensitivity
    equations are linear in S with matrix J); T[j, l] its extrapolations (harmonic
    sequence). work = (x, r, J, dp, dx, z, g, d). False when some I - h_j J0 is singular."""
    x, r, J, dp, dx, z, g, d = work
    order, n, ns = T.shape[0], y.shape[0], A.shape[0]
    for j in range(order):
        hj = H / (j + 1)
        for a in range(ns):
            for b in range(ns):
                A[a, b] = -hj * J0[0, a, b]
            A[a, a] += 1.0
        if not lu_factor(A, piv):
            return False
        z[:] = y
        for m in range(j + 1):
            _slopes(z, fr, p, t + m * hj, t_col, pcols, icols, x, r, J, dp, dx, g)
            for k in range(n):
                d[k] = hj * g[k]
            for blk in range(n // ns):
                lu_solve(A, piv, d[blk * ns:(blk + 1) * ns])
            for k in range(n):
                z[k] += d[k]
        T[j, 0, :] = z
        for l in range(1, j + 1):
            q = (j + 1.0) / (j + 1.0 - l) - 1.0
            for k in range(n):
                T[j, l, k] = T[j, l - 1, k] + (T[j, l - 1, k] - T[j - 1, l - 1, k]) / q
    return True


@njit(**_INLINE)
def _error(y, T, nonneg, ns, rtol, atol):
    """(the largest over the blocks c, S[:, 0], ... of the RMS of the last two diagonal
    tableau entries' difference weighted by atol + rtol |value|, whether every species that
    started >= 0 stays >= -atol)."""
    order, n = T.shape[0], y.shape[0]
    worst = 0.0
    ok = True
    for blk in range(n // ns):
        err = 0.0
        for k in range(blk * ns, (blk + 1) * ns):
            new = T[order - 1, order - 1, k]
            sc = atol + rtol * max(abs(y[k]), abs(new))
            err += ((new - T[order - 1, order - 2, k]) / sc) ** 2
            if k < ns and nonneg[k] and new < -atol:
                ok = False
        err = np.sqrt(err / ns)
        if not err <= worst and worst == worst:     # a NaN stays
            worst = err
    return worst, ok


@njit(**_INLINE)
def _step_factor(err, order):
    """Factor of the next step size: the standard controller limited to [0.2, 4]; 0.25 when
    the error is not a number."""
    if err == err:
        return min(4.0, max(0.2, 0.9 * max(err, 1e-10) ** (-1.0 / order)))
    return 0.25


@njit(**_JIT)
def _output(y, c_out, S_out, j):
    """c_out[j] = c, S_out[j] = S from y = [c, S[:, 0], ...]."""
    ns, nd = S_out.shape[1], S_out.shape[2]
    for a in range(ns):
        c_out[j, a] = y[a]
        for d in range(nd):
            S_out[j, a, d] = y[ns * (1 + d) + a]


@njit(**_JIT)
def extrapolate_sensitivities(c0, S0, fields_row, p, t_out, rtol, atol, order, t_col,
                              max_steps, pcols, icols, nf_p, c_out, S_out):
    """Adaptive linearly implicit Euler extrapolation of c and S = dc/dθ together.

    As ``extrapolate`` of ``_drivers_src.py`` (same steps, same tableau, same controller) on
    y = [c, S]; the error is the largest block norm over c and the columns of S. θ: the
    parameters pcols, then the input columns icols; nf_p = (nf, np) sizes the work arrays.
    From c0 [ns], S0 [ns, nd] at t_out[0], writes c_out [nt, ns] and S_out [nt, ns, nd].
    Returns the number of accepted steps, or -1 on failure.
    """
    ns, nd = c0.shape[0], S0.shape[1]
    n = ns * (1 + nd)
    fr = fields_row.reshape(1, -1).copy()
    y = np.empty(n)
    y[:ns] = c0
    for d in range(nd):
        y[ns * (1 + d):ns * (2 + d)] = S0[:, d]
    work = (np.empty((1, ns)), np.empty((1, ns)), np.empty((1, ns, ns)),
            np.empty((1, ns, nf_p[1])), np.empty((1, ns, nf_p[0])), np.empty(n),
            np.empty(n), np.empty(n))
    J0, A = np.empty((1, ns, ns)), np.empty((ns, ns))
    piv = np.empty(ns, dtype=np.int64)
    T = np.empty((order, order, n))
    nonneg = c0 >= 0.0
    _output(y, c_out, S_out, 0)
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
        work[0][0, :] = y[:ns]
        jacobian(work[0], fr, p, J0)
        ok = _tableau(y, fr, p, t, H, t_col, pcols, icols, J0, A, piv, work, T)
        err = 0.0
        if ok:
            err, ok = _error(y, T, nonneg, ns, rtol, atol)
            ok = ok and err == err and err <= 1.0
        fac = _step_factor(err, order)
        if not ok:
            h = H * min(fac, 0.5)
            if h <= 1e-14 * max(abs(t), span):
                return -1
            continue
        for k in range(n):
            v = T[order - 1, order - 1, k]
            y[k] = 0.0 if k < ns and nonneg[k] and v < 0.0 else v
        accepted += 1
        if last:
            t = t_out[j_out]
            _output(y, c_out, S_out, j_out)
            j_out += 1
            h = max(h, H * fac) if H < h else H * fac
        else:
            t += H
            h = H * fac
    return accepted if j_out >= t_out.shape[0] else -1
