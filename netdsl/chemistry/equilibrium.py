"""Steady states of a compiled network along one input: continuation, stability, sensitivity.

``sweep(compiled, "TGFb", values, fields_row, p)`` solves rates(c*, x(u), p(u)) = 0 for each
value u of an input column or a parameter, by Newton on the analytic Jacobian, starting from
the previous solution (natural-parameter continuation). The first point (or a point where
Newton fails) is first relaxed by backward-Euler steps of growing length. The solvers are
those of ``netdsl.chemistry.steady``, here on one point at a time.
Stability: all eigenvalues of J = d rates/d c have real part < 0. Sensitivity by the implicit
function theorem: d c*/d u = -J^{-1} d rates/d u.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from netdsl.chemistry.steady import newton, relax
from netdsl.codegen import CompiledSystem
from netdsl.errors import NetdslError, SolverError


@dataclass(frozen=True)
class EquilibriumSweep:
    """Steady states along ``input_name``; nv values, ns species."""

    input_name: str
    state_names: tuple[str, ...]
    values: np.ndarray          # [nv] input values
    states: np.ndarray          # [nv, ns] steady states
    stable: np.ndarray          # [nv] bool: all Jacobian eigenvalues have real part < 0
    max_real_eig: np.ndarray    # [nv] largest real part of the Jacobian eigenvalues (1/year)
    sensitivity: np.ndarray     # [nv, ns] d c*/d input

    def column(self, name: str) -> np.ndarray:
        """Steady state of one species along the sweep [nv]."""
        return self.states[:, self.state_names.index(name)]

    def write_csv(self, path: str | Path) -> None:
        """Columns: input, each species, d<species>/d<input> for each species, stable (0/1)."""
        header = ([self.input_name, *self.state_names]
                  + [f"d{s}/d{self.input_name}" for s in self.state_names] + ["stable"])
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for u, c, s, st in zip(self.values, self.states, self.sensitivity, self.stable):
                w.writerow([repr(float(u)), *map(repr, c.tolist()), *map(repr, s.tolist()),
                            int(st)])


def _setter(compiled: CompiledSystem, input_name: str, fields_row, p):
    """Function u -> (row [1, nf], p [np], d rates/d u as (kernel, index))."""
    base_row = np.asarray(fields_row, dtype=np.float64).reshape(1, compiled.nf)
    base_p = compiled.params(p)
    if input_name in compiled.input_names:
        col = compiled.input_index(input_name)
        is_prescribed = col in compiled.prescribed_columns

        def at(u):
            row = base_row.copy()
            if is_prescribed:  # set directly: the prescribed formula is bypassed
                row = compiled.prescribe(row, base_p)
                row[0, col] = u
            else:
                row[0, col] = u
                row = compiled.prescribe(row, base_p)
            return row, base_p

        return at, lambda c, row, pp: compiled.d_inputs(c, row, pp)[0, :, col]
    if input_name in compiled.param_names:
        k = compiled.param_index(input_name)

        def at(u):
            pp = base_p.copy()
            pp[k] = u
            compiled.check_params(pp)
            return compiled.prescribe(base_row, pp), pp

        return at, lambda c, row, pp: compiled.d_params(c, row, pp)[0, :, k]
    raise NetdslError(f"{input_name!r} is neither an input column {compiled.input_names} nor a "
                      f"parameter {compiled.param_names}")


def _solve_point(compiled: CompiledSystem, c, row, p) -> tuple[np.ndarray, bool]:
    """Newton from c [ns] at one input row [1, nf]: (c [ns], converged); a singular Jacobian
    ends it unconverged."""
    x, ok = newton(compiled, np.asarray(c, dtype=np.float64)[None], row, p, tol=1e-12,
                   max_iter=50, least_squares=False)
    return x[0], bool(ok[0])


def sweep(compiled: CompiledSystem, input_name: str, values, fields_row, p,
          c_guess=None) -> EquilibriumSweep:
    """Steady states for each value of ``input_name`` (an input column or a parameter).

    values [nv]; fields_row [nf] holds the other input columns; p [np] or None (defaults);
    c_guess [ns] starts Newton at the first value (otherwise pseudo-transient relaxation from
    the system's initial state). Raises SolverError naming the value and residual norm.
    """
    at, d_du = _setter(compiled, input_name, fields_row, p)
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    ns = compiled.ns
    states, sens = np.empty((values.size, ns)), np.empty((values.size, ns))
    maxre = np.empty(values.size)
    init = np.array(compiled.system.initial or np.zeros(ns), dtype=np.float64)
    guess = None if c_guess is None else np.asarray(c_guess, dtype=np.float64)
    for i, u in enumerate(values):
        row, pp = at(u)
        if guess is None:
            try:
                guess = relax(compiled, init, row, pp)
            except SolverError:
                guess = init
        c, ok = _solve_point(compiled, guess, row, pp)
        if not ok:
            try:
                c, ok = _solve_point(compiled, relax(compiled, guess, row, pp), row, pp)
            except SolverError:
                ok = False
        if not ok:
            res = np.linalg.norm(compiled.rates(c[None], row, pp))
            raise SolverError(f"no steady state found for {input_name} = {u:g}: Newton did not "
                              f"converge (residual norm {res:.3g})")
        J = compiled.jacobian(c[None], row, pp)[0]
        maxre[i] = np.max(np.linalg.eigvals(J).real)
        try:
            sens[i] = -np.linalg.solve(J, d_du(c[None], row, pp))
        except np.linalg.LinAlgError:
            sens[i] = np.nan
        states[i], guess = c, c
    return EquilibriumSweep(input_name, compiled.state_names, values, states, maxre < 0, maxre,
                            sens)
