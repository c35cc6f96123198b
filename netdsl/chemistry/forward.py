"""Forward sensitivities of a well-mixed network: dc/dθ along a trajectory and at a steady
state, for θ a chosen set of parameters and constant input columns.

    dS/dt = J(c) S + ∂f/∂θ,   S = dc/dθ [ns, nd]

J = ∂f/∂c and ∂f/∂θ come from the generated kernels (``jacobian``, ``d_params``,
``d_inputs``; docs/theory.md, calibration). Both are total derivatives through the
prescribed input columns, which are filled from p (and the time) by ``prescribe``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.integrate
import scipy.sparse

from netdsl.chemistry.adaptive import request
from netdsl.codegen import CompiledSystem
from netdsl.errors import NetdslError, SolverError
from netdsl.network.odesystem import TIME


@dataclass(frozen=True)
class Directions:
    """The columns of S: first d/d p[params[j]] (int [kp]), then d/d fields[inputs[j]] for
    input columns held constant in time (int [kf]); nd = kp + kf."""

    params: np.ndarray
    inputs: np.ndarray

    @property
    def size(self) -> int:
        return len(self.params) + len(self.inputs)


class _Augmented:
    """Right-hand side and block-diagonal Jacobian of y = [c, S[:, 0], ..., S[:, nd-1]]."""

    def __init__(self, compiled: CompiledSystem, fields_row, p, directions: Directions):
        self.k, self.p = compiled.kernels, p
        self.ns, self.nd = compiled.ns, directions.size
        self.params = np.asarray(directions.params, dtype=np.int64)
        self.inputs = np.asarray(directions.inputs, dtype=np.int64)
        self.row = compiled.prescribe(np.asarray(fields_row, dtype=np.float64)
                                      .reshape(1, compiled.nf), p)
        self.t_col = compiled.input_names.index(TIME) if TIME in compiled.input_names else -1
        self.r = np.empty((1, self.ns))
        self.J = np.empty((1, self.ns, self.ns))
        self.dp = np.empty((1, self.ns, compiled.np_))
        self.dx = np.empty((1, self.ns, compiled.nf))

    def _at(self, t, y):
        if self.t_col >= 0:
            self.row[0, self.t_col] = t
            self.k.prescribe(self.row, self.p)
        return np.ascontiguousarray(y[:self.ns]).reshape(1, self.ns)

    def d_theta(self, c) -> np.ndarray:
        """∂f/∂θ [ns, nd] at c [1, ns] (self.row current)."""
        out = np.empty((self.ns, self.nd))
        kp = len(self.params)
        if kp:
            self.k.d_params(c, self.row, self.p, self.dp)
            out[:, :kp] = self.dp[0][:, self.params]
        if len(self.inputs):
            self.k.d_inputs(c, self.row, self.p, self.dx)
            out[:, kp:] = self.dx[0][:, self.inputs]
        return out

    def rhs(self, t, y):
        c = self._at(t, y)
        self.k.rates(c, self.row, self.p, self.r)
        if self.nd == 0:
            return self.r[0].copy()
        self.k.jacobian(c, self.row, self.p, self.J)
        S = y[self.ns:].reshape(self.nd, self.ns).T
        dS = self.J[0] @ S + self.d_theta(c)
        return np.concatenate([self.r[0], dS.T.ravel()])

    def jac(self, t, y):
        c = self._at(t, y)
        self.k.jacobian(c, self.row, self.p, self.J)
        return scipy.sparse.kron(scipy.sparse.identity(self.nd + 1, format="csc"),
                                 scipy.sparse.csc_array(self.J[0]), format="csc")


def _check_directions(compiled: CompiledSystem, directions: Directions) -> None:
    """A NetdslError for an index out of range, a prescribed or the time column."""
    for j in directions.params:
        if not 0 <= j < compiled.np_:
            raise NetdslError(f"parameter index {j} out of range 0..{compiled.np_ - 1}")
    for j in directions.inputs:
        if not 0 <= j < compiled.nf:
            raise NetdslError(f"input column {j} out of range 0..{compiled.nf - 1}")
        name = compiled.input_names[j]
        if j in compiled.prescribed_columns or name == TIME:
            raise NetdslError(f"input {name!r} is not a constant input column: a sensitivity "
                              "direction must be an input that is neither prescribed nor t")


def integrate_sensitivities(compiled: CompiledSystem, c0, S0, fields_row, p, t_out,
                            directions: Directions, *, rtol: float = 1e-8,
                            atol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """(c [nt, ns], S [nt, ns, nd]) at the increasing times t_out [nt] (year), from c0 [ns]
    and S0 [ns, nd] at t_out[0]. fields_row [nf] and p [np] as ``simulate_well_mixed``
    (prescribed columns are filled from p); a SolverError where the integration fails."""
    t_out, p, _, _ = request(compiled, t_out, p, rtol, None)
    _check_directions(compiled, directions)
    ns, nd = compiled.ns, directions.size
    c0 = np.asarray(c0, dtype=np.float64).reshape(ns)
    S0 = np.asarray(S0, dtype=np.float64).reshape(ns, nd)
    system = _Augmented(compiled, fields_row, p, directions)
    y0 = np.concatenate([c0, S0.T.ravel()])
    c = np.empty((t_out.size, ns))
    S = np.empty((t_out.size, ns, nd))
    c[0], S[0] = c0, S0
    if t_out.size > 1:
        sol = scipy.integrate.solve_ivp(system.rhs, (t_out[0], t_out[-1]), y0, method="BDF",
                                        t_eval=t_out, rtol=rtol, atol=atol, jac=system.jac)
        if sol.status != 0:
            raise SolverError(f"sensitivity integration failed between t = {t_out[0]:g} and "
                              f"{t_out[-1]:g} year: {sol.message}")
        y = sol.y.T
        c[1:] = y[1:, :ns]
        S[1:] = y[1:, ns:].reshape(t_out.size - 1, nd, ns).transpose(0, 2, 1)
    return c, S


def steady_state_sensitivities(compiled: CompiledSystem, c0, S0, fields_row, p,
                               directions: Directions, *, rtol: float = 1e-8,
                               atol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """(c [ns], S [ns, nd]) at the steady state reached from c0 [ns] (S0 [ns, nd] its
    sensitivities), as PEtab's pre-equilibration; a SolverError naming the largest rate when
    no steady state is reached."""
    raise NotImplementedError("netdsl.chemistry.forward is being written")
