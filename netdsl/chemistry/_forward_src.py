"""Template of the per-network forward-sensitivity driver (the well-mixed extrapolation
integrator of ``_drivers_src.py`` carried over to Y = [c | S]); never imported by itself.

``netdsl.chemistry.forward`` binds it to one kernel module (``netdsl.codegen.cache.bind``
prepends ``from <kernel module> import rates, jacobian, prescribe, d_params, d_inputs``) and
loads it through the code cache beside the kernel module, as ``netdsl.chemistry.drivers``.
Y is [ns, 1 + nd]: column 0 is c, column 1 + d is S[:, d], so that one solve or product runs
over a row of columns at once. Units: c in concentration, t in year. All arrays float64,
C-contiguous.
"""
import numpy as np
from numba import njit

from netdsl.chemistry.linalg import lu_factor

_JIT = dict(cache=True, error_model="numpy")
_NOGIL = dict(_JIT, nogil=True)      # conditions may be integrated by several threads at once


@njit(**_JIT)
def _solve_columns(A, piv, B):
    """Solve A X = B in place in B [n, m] with the factors of ``lu_factor`` (each column as
    ``lu_solve`` does it; zero factors skipped)."""
    n, m = B.shape
    for k in range(n):
        r = piv[k]
        if r != k:
            for col in range(m):
                B[k, col], B[r, col] = B[r, col], B[k, col]
    for k in range(n):
        for r in range(k + 1, n):
            a = A[r, k]
            if a != 0.0:
                for col in range(m):
                    B[r, col] -= a * B[k, col]
    for k in range(n - 1, -1, -1):
        for j in range(k + 1, n):
            a = A[k, j]
            if a != 0.0:
                for col in range(m):
                    B[k, col] -= a * B[j, col]
        for col in range(m):
            B[k, col] /= A[k, k]


@njit(**_JIT)
def _slopes(Y, fr, p, t, t_col, pcols, icols, x, r, J, dp, dx, G):
    """G = [f(c) | J(c) S + ∂f/∂θ] [ns, 1 + nd] at time t (a time column is set and prescribe
    re-run). x [1, ns], r [1, ns], J [1, ns, ns], dp [1, ns, np], dx [1, ns, nf]: work."""
    ns, m = Y.shape
    kp = pcols.shape[0]
    if t_col >= 0:
        fr[0, t_col] = t
        prescribe(fr, p)
    x[0, :] = Y[:, 0]
    rates(x, fr, p, r)
    G[:, 0] = r[0, :]
    if m == 1:
        return
    jacobian(x, fr, p, J)
    if kp > 0:
        d_params(x, fr, p, dp)
    if m - 1 > kp:
        d_inputs(x, fr, p, dx)
    for a in range(ns):
        for d in range(m - 1):
            G[a, 1 + d] = dp[0, a, pcols[d]] if d < kp else dx[0, a, icols[d - kp]]
        for b in range(ns):
            jab = J[0, a, b]
            if jab != 0.0:
                for d in range(1, m):
                    G[a, d] += jab * Y[b, d]


@njit(**_JIT)
def _tableau(Y, fr, p, t, H, t_col, pcols, icols, J0, A, piv, work, T):
    """Fill the extrapolation tableau T[order, order, ns, 1 + nd] of one macro step H from Y
    at t with the Jacobian J0 [1, ns, ns] at its start: T[j, 0] is linearly implicit Euler
    with j + 1 substeps, the one matrix I - h_j J0 for c and every column of S (the
    sensitivity equations are linear in S with matrix J); T[j, l] its extrapolations
    (harmonic sequence). work = (x, r, J, dp, dx, Z, G). False when I - h_j J0 is singular."""
    x, r, J, dp, dx, Z, G = work
    order, ns, m = T.shape[0], Y.shape[0], Y.shape[1]
    for j in range(order):
        hj = H / (j + 1)
        for a in range(ns):
            for b in range(ns):
                A[a, b] = -hj * J0[0, a, b]
            A[a, a] += 1.0
        if not lu_factor(A, piv):
            return False
        Z[:, :] = Y
        for s in range(j + 1):
            _slopes(Z, fr, p, t + s * hj, t_col, pcols, icols, x, r, J, dp, dx, G)
            for a in range(ns):
                for col in range(m):
                    G[a, col] = hj * G[a, col]
            _solve_columns(A, piv, G)
            for a in range(ns):
                for col in range(m):
                    Z[a, col] += G[a, col]
        T[j, 0] = Z
        for l in range(1, j + 1):
            q = (j + 1.0) / (j + 1.0 - l) - 1.0
            for a in range(ns):
                for col in range(m):
                    T[j, l, a, col] = (T[j, l - 1, a, col]
                                       + (T[j, l - 1, a, col] - T[j - 1, l - 1, a, col]) / q)
    return True


@njit(**_JIT)
def _error(Y, T, nonneg, rtol, atol, scale, acc):
    """(the largest over the columns c, S[:, 0], ... of the RMS of the last two diagonal
    tableau entries' difference weighted by atol / scale[col] + rtol |value|, whether every
    species that started >= 0 stays >= -atol). acc [1 + nd] is work."""
    order, ns, m = T.shape[0], Y.shape[0], Y.shape[1]
    ok = True
    acc[:] = 0.0
    for k in range(ns):
        for col in range(m):
            new = T[order - 1, order - 1, k, col]
            sc = atol / scale[col] + rtol * max(abs(Y[k, col]), abs(new))
            acc[col] += ((new - T[order - 1, order - 2, k, col]) / sc) ** 2
        if nonneg[k] and T[order - 1, order - 1, k, 0] < -atol:
            ok = False
    worst = 0.0
    for col in range(m):
        err = np.sqrt(acc[col] / ns)
        if not err <= worst and worst == worst:     # a NaN stays
            worst = err
    return worst, ok


@njit(**_JIT)
def _step_factor(err, order):
    """Factor of the next step size: the standard controller limited to [0.2, 4]; 0.25 when
    the error is not a number."""
    if err == err:
        return min(4.0, max(0.2, 0.9 * max(err, 1e-10) ** (-1.0 / order)))
    return 0.25


@njit(**_JIT)
def _accept(Y, T, nonneg):
    """Y = the last diagonal tableau entry, species that started >= 0 clipped at 0."""
    order, ns = T.shape[0], Y.shape[0]
    Y[:, :] = T[order - 1, order - 1]
    for k in range(ns):
        if nonneg[k] and Y[k, 0] < 0.0:
            Y[k, 0] = 0.0


@njit(**_JIT)
def _work(ns, m, nf, np_, order):
    """(J0, A, piv, acc, T, work) of one integration: see _tableau and _error."""
    work = (np.empty((1, ns)), np.empty((1, ns)), np.empty((1, ns, ns)),
            np.empty((1, ns, np_)), np.empty((1, ns, nf)), np.empty((ns, m)),
            np.empty((ns, m)))
    return (np.empty((1, ns, ns)), np.empty((ns, ns)), np.empty(ns, dtype=np.int64),
            np.empty(m), np.empty((order, order, ns, m)), work)


@njit(**_NOGIL)
def extrapolate_sensitivities(Y, fields_row, p, t_out, rtol, atol, order, t_col, max_steps,
                              pcols, icols, scale, Y_out):
    """Adaptive linearly implicit Euler extrapolation of c and S = dc/dθ together.

    As ``extrapolate`` of ``_drivers_src.py`` (same steps, tableau and controller) on
    Y = [c | S] [ns, 1 + nd] (the start at t_out[0], advanced in place); the error is the
    largest column norm, column j's absolute tolerance atol / scale[j] (scale [1 + nd],
    scale[0] = 1). θ: the parameters pcols, then the input columns icols. Writes
    Y_out [nt, ns, 1 + nd]. Returns the number of accepted steps, or -1 on failure.
    """
    ns, m = Y.shape
    fr = fields_row.reshape(1, -1).copy()
    J0, A, piv, acc, T, work = _work(ns, m, fr.shape[1], p.shape[0], order)
    nonneg = Y[:, 0] >= 0.0
    Y_out[0] = Y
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
        work[0][0, :] = Y[:, 0]
        jacobian(work[0], fr, p, J0)
        ok = _tableau(Y, fr, p, t, H, t_col, pcols, icols, J0, A, piv, work, T)
        err = 0.0
        if ok:
            err, ok = _error(Y, T, nonneg, rtol, atol, scale, acc)
            ok = ok and err == err and err <= 1.0
        fac = _step_factor(err, order)
        if not ok:
            h = H * min(fac, 0.5)
            if h <= 1e-14 * max(abs(t), span):
                return -1
            continue
        _accept(Y, T, nonneg)
        accepted += 1
        if last:
            t = t_out[j_out]
            Y_out[j_out] = Y
            j_out += 1
            h = max(h, H * fac) if H < h else H * fac
        else:
            t += H
            h = H * fac
    return accepted if j_out >= t_out.shape[0] else -1
