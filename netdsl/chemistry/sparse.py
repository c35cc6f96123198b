"""Well-mixed integration of large networks with a sparse Jacobian (scipy sparse LU).

The same method as ``_drivers_src.extrapolate`` (adaptive linearly implicit Euler
extrapolation, harmonic sequence 1..order, Jacobian at each macro-step start, error from the
last two diagonal tableau entries), but the linear systems (I - h_j J) are factored by
GMRES preconditioned by an incomplete LU (``scipy.sparse.linalg.spilu``) on the kernel's CSR
Jacobian, solved to a relative residual of 1e-13 (exact sparse LU when GMRES does not get
there): a complete LU of a random reaction graph fills in almost densely (3,000 species:
18 k non-zeros -> 2.5 M in L + U), the incomplete one stays near nnz. Memory O(nnz) instead of
8 ns^2 bytes, no O(ns^3) dense LU. Used by ``simulate_well_mixed`` above SPARSE_SPECIES.
Units: c in concentration, t in year.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from netdsl.chemistry.adaptive import request
from netdsl.chemistry.stepsize import after_acceptance, after_rejection, step_factor
from netdsl.codegen import CompiledSystem
from netdsl.errors import SolverError

#: simulate_well_mixed uses this integrator for networks with more solved species.
SPARSE_SPECIES = 300


def _factor(A: scipy.sparse.csc_array):
    """A solve(b) function for A x = b: ILU-preconditioned GMRES, exact LU as the fallback.

    Raises RuntimeError when A is exactly singular."""
    exact = []

    def lu_solve(b):
        if not exact:
            exact.append(scipy.sparse.linalg.splu(A))
        return exact[0].solve(b)

    try:
        ilu = scipy.sparse.linalg.spilu(A, drop_tol=1e-6, fill_factor=10)
    except RuntimeError:
        return lu_solve
    M = scipy.sparse.linalg.LinearOperator(A.shape, ilu.solve)

    def solve(b):
        x, info = scipy.sparse.linalg.gmres(A, b, M=M, rtol=1e-13, atol=0.0, restart=40,
                                            maxiter=10)
        return x if info == 0 and np.all(np.isfinite(x)) else lu_solve(b)

    return solve


class _Point:
    """The kernels at one well-mixed point: rates and the sparse Jacobian at time t (a time
    column of fields follows t and re-runs prescribe)."""

    def __init__(self, compiled: CompiledSystem, fields_row, p, t_col: int):
        self.compiled, self.kernels, self.p, self.t_col = compiled, compiled.kernels, p, t_col
        ns = compiled.ns
        self.fr = np.ascontiguousarray(fields_row, dtype=np.float64).reshape(
            1, compiled.nf).copy()
        self.values = np.empty((1, compiled.nnz))
        self.fz = np.empty((1, ns))
        self.identity = scipy.sparse.identity(ns, format="csr")

    def _set_time(self, t: float) -> None:
        if self.t_col >= 0:
            self.fr[0, self.t_col] = t
            self.kernels.prescribe(self.fr, self.p)

    def rates(self, z: np.ndarray, t: float) -> np.ndarray:
        """dc/dt [ns] at state z [ns] and time t."""
        self._set_time(t)
        self.kernels.rates(z.reshape(1, -1), self.fr, self.p, self.fz)
        return self.fz[0].copy()

    def jacobian(self, y: np.ndarray, t: float) -> scipy.sparse.csr_array:
        """d rates / d c [ns, ns] at y [ns] and t (CSR)."""
        self._set_time(t)
        ns = self.compiled.ns
        self.kernels.jacobian_values(y.reshape(1, ns), self.fr, self.p, self.values)
        return scipy.sparse.csr_array((self.values[0], self.compiled.jacobian_indices,
                                       self.compiled.jacobian_indptr), shape=(ns, ns))


def _tableau(point: _Point, y: np.ndarray, t: float, H: float, order: int):
    """The extrapolation tableau (rows of arrays [ns]) of one macro step H from y at t, or None
    when some I - h_j J is exactly singular or a substep is not finite."""
    J, identity = point.jacobian(y, t), point.identity
    T = []
    for j in range(order):
        hj = H / (j + 1)
        z = y.copy()
        try:
            solve = _factor(scipy.sparse.csc_array(identity - hj * J))
            for m in range(j + 1):
                z += solve(hj * point.rates(z, t + m * hj))
        except RuntimeError:          # exactly singular
            return None
        row = [z]
        for l in range(1, j + 1):
            q = (j + 1.0) / (j + 1.0 - l) - 1.0
            row.append(row[l - 1] + (row[l - 1] - T[j - 1][l - 1]) / q)
        T.append(row)
        if not np.all(np.isfinite(z)):
            return None
    return T


def integrate_sparse(compiled: CompiledSystem, c0, fields_row, p, t_out, *, rtol: float = 1e-6,
                     atol: float = 1e-9, order: int | None = None,
                     max_steps: int = 1_000_000) -> np.ndarray:
    """c [nt, ns] at the increasing times t_out [nt] (year), from c0 [ns] at t_out[0].

    fields_row [nf] with prescribed columns filled (a time column follows t and re-runs
    prescribe); order defaults to 4 for rtol >= 1e-7, else 6. Raises SolverError on failure.
    """
    t_out, p, order, t_col = request(compiled, t_out, p, rtol, order)
    y = np.ascontiguousarray(c0, dtype=np.float64).reshape(compiled.ns).copy()
    point = _Point(compiled, fields_row, p, t_col)
    nonneg = y >= 0.0
    c_out = np.empty((t_out.size, compiled.ns))
    c_out[0] = y
    t, span = t_out[0], t_out[-1] - t_out[0]
    h = 1e-3 * span if span > 0.0 else 0.0
    j_out = 1
    for _ in range(max_steps):
        if j_out >= t_out.size:
            return c_out
        last = t_out[j_out] - t <= h * (1.0 + 1e-12)
        H = t_out[j_out] - t if last else h
        T = _tableau(point, y, t, H, order)
        ok, err = T is not None, np.nan
        if ok:
            new, prev = T[-1][-1], T[-1][-2]
            scale = atol + rtol * np.maximum(np.abs(y), np.abs(new))
            err = float(np.sqrt(np.mean(((new - prev) / scale) ** 2)))
            ok = bool(np.all(~nonneg | (new >= -atol))) and err == err and err <= 1.0
        fac = step_factor(err, order)
        if not ok:
            h = after_rejection(H, fac, t, span)
            if h == 0.0:
                break
            continue
        y = np.where(nonneg & (T[-1][-1] < 0.0), 0.0, T[-1][-1])
        h = after_acceptance(H, h, fac, last)
        if last:
            t = t_out[j_out]
            c_out[j_out] = y
            j_out += 1
        else:
            t += H
    if j_out >= t_out.size:
        return c_out
    raise SolverError(f"sparse adaptive integration failed (step size underflow or {max_steps} "
                      f"steps) between t = {t_out[0]:g} and {t_out[-1]:g} year")
