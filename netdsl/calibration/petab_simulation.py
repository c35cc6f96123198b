"""The simulations of a PEtab problem with their sensitivities to the estimated
parameters (the start of each from its initial values or its pre-equilibration, see
``petab_objective``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from netdsl.calibration.petab_mapping import Condition


@dataclass
class Start:
    """The start of one simulation: c0 [ns], S0 [ns, nd], the directions (parameter
    indices [nd]) and C [nd, nx] with dc/dx = S C."""

    c0: np.ndarray
    S0: np.ndarray
    directions: np.ndarray
    C: np.ndarray


def _rows(R: np.ndarray) -> np.ndarray:
    return np.nonzero(np.any(R != 0, axis=1))[0]


class Simulator:
    """Simulations of the conditions of a problem with their sensitivities."""

    def __init__(self, model, nx: int, general: bool, rtol: float, atol: float):
        self.model, self.nx, self.general = model, nx, general
        self.rtol, self.atol = rtol, atol
        self.row = model.system.input_row({})
        self.init_index = {model.state_index(s): model.param_index(p)
                           for s, p in model.init_param.items()}
        self._x, self._steady = None, {}

    def initial(self, p: np.ndarray, overrides: dict) -> tuple[np.ndarray, np.ndarray]:
        """(c0 [ns], dc0/dp [ns, np]) with a condition's overrides applied."""
        c0, G = self.model.initial(p)
        for i, (const, _) in overrides.items():
            G[i] = 0.0
            if i in self.init_index:
                c0[i] = p[self.init_index[i]]
                G[i, self.init_index[i]] = 1.0
            else:
                c0[i] = const
        return c0, G

    def preequilibrate(self, cond: Condition, x_lin: np.ndarray, grad: bool):
        """(c_ss [ns], S_ss [ns, k], the directions D_pre [k], dp/dx_lin [np, nx]) of the
        condition's pre-equilibration; computed once per pre-equilibration condition and x
        (simulation conditions share it)."""
        from netdsl.chemistry.forward import Directions, steady_state_sensitivities
        key = (cond.preeq, grad)
        if self._x is None or not np.array_equal(self._x, x_lin):
            self._x, self._steady = x_lin.copy(), {}
        if key not in self._steady:
            p_pre, R_pre = cond.p_pre.values(x_lin), cond.p_pre.matrix(self.nx)
            c0_pre, G_pre = self.initial(p_pre, cond.init_pre)
            D_pre = _rows(R_pre) if grad else np.zeros(0, dtype=np.int64)
            c_ss, S_ss = steady_state_sensitivities(
                self.model.compiled, c0_pre, G_pre[:, D_pre], self.row, p_pre,
                Directions(D_pre, np.zeros(0, dtype=np.int64)), rtol=self.rtol,
                atol=self.atol)
            self._steady[key] = (c_ss, S_ss, D_pre, R_pre)
        return self._steady[key]

    def start(self, cond: Condition, x_lin: np.ndarray, grad: bool) -> Start:
        p = cond.p_sim.values(x_lin)
        R = cond.p_sim.matrix(self.nx)
        c0, G = self.initial(p, cond.init_sim)
        D = _rows(R) if grad else np.zeros(0, dtype=np.int64)
        if not cond.preeq:
            return Start(c0, G[:, D], D, R[D])
        c_ss, S_ss, D_pre, R_pre = self.preequilibrate(cond, x_lin, grad)
        reinit = np.array(sorted(cond.init_sim), dtype=np.int64)
        start = c_ss.copy()
        start[reinit] = c0[reinit]
        if not grad:
            return Start(start, np.zeros((len(start), 0)), D, R[D])
        if not self.general:
            D = np.union1d(D, D_pre)
            S0 = np.zeros((len(start), len(D)))
            S0[:, np.searchsorted(D, D_pre)] = S_ss
            S0[reinit] = G[reinit][:, D]
            return Start(start, S0, D, R[D])
        M = S_ss @ R_pre[D_pre]
        M[reinit] = G[reinit] @ R
        rows = _rows(M)
        D = np.setdiff1d(D, list(self.init_index.values()))
        homogeneous = np.array([self.init_index[i] for i in rows], dtype=np.int64)
        S0 = np.zeros((len(start), len(D) + len(rows)))
        S0[rows, len(D) + np.arange(len(rows))] = 1.0
        return Start(start, S0, np.concatenate([D, homogeneous]),
                     np.vstack([R[D], M[rows]]))

    def run(self, cond: Condition, x_lin: np.ndarray, grad: bool):
        """(times [nt], c [nt, ns], dc/dx [nt, ns, nx] or None) at the condition's
        measurement times (inf: the steady state of the simulation condition)."""
        from netdsl.chemistry.forward import (Directions, integrate_sensitivities,
                                              steady_state_sensitivities)
        s = self.start(cond, x_lin, grad)
        p = cond.p_sim.values(x_lin)
        directions = Directions(s.directions, np.zeros(0, dtype=np.int64))
        times = np.unique(np.concatenate([b.times for b in cond.blocks]))
        finite = times[np.isfinite(times)]
        t_out = finite if finite.size and finite[0] == 0 else np.concatenate([[0.0], finite])
        c, S = integrate_sensitivities(self.model.compiled, s.c0, s.S0, self.row, p, t_out,
                                       directions, rtol=self.rtol, atol=self.atol)
        c, S = c[t_out.size - finite.size:], S[t_out.size - finite.size:]
        if finite.size < times.size:
            c_ss, S_ss = steady_state_sensitivities(self.model.compiled, s.c0, s.S0,
                                                    self.row, p, directions, rtol=self.rtol,
                                                    atol=self.atol)
            c, S = np.concatenate([c, c_ss[None]]), np.concatenate([S, S_ss[None]])
        return times, c, (S @ s.C if grad else None)
