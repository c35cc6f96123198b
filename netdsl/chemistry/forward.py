"""Forward sensitivities of a well-mixed network: dc/dθ along a trajectory and at a steady
state, for θ a chosen set of parameters and constant input columns.

    dS/dt = J(c) S + ∂f/∂θ,   S = dc/dθ [ns, nd]

J = ∂f/∂c and ∂f/∂θ come from the generated kernels (``jacobian``, ``d_params``,
``d_inputs``; docs/theory.md §13). Both are total derivatives through the
prescribed input columns, which are filled from p (and the time) by ``prescribe``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from netdsl.chemistry import linalg
from netdsl.chemistry.adaptive import request
from netdsl.chemistry.drivers import drivers
from netdsl.chemistry.steady import newton
from netdsl.codegen import CompiledSystem, cache, notice
from netdsl.errors import NetdslError, SolverError
from netdsl.network.odesystem import TIME


@dataclass(frozen=True)
class Directions:
    """The columns of S: first d/d p[params[j]] (int [kp]), then d/d fields[inputs[j]] for
    input columns held constant in time (int [kf]); nd = kp + kf."""

    params: np.ndarray
    inputs: np.ndarray

    def __post_init__(self):
        for name in ("params", "inputs"):
            object.__setattr__(self, name, np.array(getattr(self, name), dtype=np.int64)
                               .reshape(-1))

    @property
    def size(self) -> int:
        return len(self.params) + len(self.inputs)


_TEMPLATE = Path(__file__).parent / "_forward_src.py"
_KERNELS = ("rates", "jacobian", "prescribe", "d_params", "d_inputs")
_LOADED: dict[Path, ModuleType] = {}             # kernel module path -> its driver module


def _driver(compiled: CompiledSystem) -> ModuleType:
    """The forward-sensitivity driver (``_forward_src.py``) bound to ``compiled``'s kernels,
    cached beside them (as ``netdsl.chemistry.drivers``)."""
    if compiled.path not in _LOADED:
        module = cache.load_module(
            cache.bind(_TEMPLATE, compiled.kernels, _KERNELS), "netdsl_forward",
            depends=(Path(linalg.__file__),), directory=compiled.path.parent)
        notice.join(module.__name__, compiled.kernels.__name__)
        _LOADED[compiled.path] = module
    return _LOADED[compiled.path]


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


def default_order(rtol: float) -> int:
    """Extrapolation depth of value and gradient: 6 for rtol >= 1e-7, else 8 (two more than
    ``adaptive.integrate``: S needs more steps than c at a low order, while c costs about the
    same; docs/theory.md §13.3)."""
    return 6 if rtol >= 1e-7 else 8


def _column_scales(p, row, directions: Directions) -> np.ndarray:
    """[1, |θ_1|, ..., |θ_nd|] (1 where θ_j = 0): S[:, j] is controlled with the absolute
    tolerance atol / |θ_j|, so that θ_j S[:, j], which has the units of c, is as accurate as
    c (the parameter scaling of CVODES)."""
    theta = np.abs(np.concatenate([p[directions.params], row[directions.inputs]]))
    return np.concatenate([[1.0], np.where(theta > 0.0, theta, 1.0)])


def integrate_sensitivities(compiled: CompiledSystem, c0, S0, fields_row, p, t_out,
                            directions: Directions, *, rtol: float = 1e-8,
                            atol: float = 1e-10, order: int | None = None,
                            max_steps: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
    """(c [nt, ns], S [nt, ns, nd]) at the increasing times t_out [nt] (year), from c0 [ns]
    and S0 [ns, nd] at t_out[0]. fields_row [nf] and p [np] as ``simulate_well_mixed``
    (prescribed columns are filled from p; a time column follows the integration time); a
    SolverError where the integration fails.

    The integrator of ``adaptive.integrate`` (linearly implicit Euler extrapolation) on
    [c, S], with the error of θ_j S[:, j] controlled as that of c (``_column_scales``);
    nd = 0 is that integration itself (``extrapolate``). order (2..8) defaults to
    ``default_order(rtol)``.
    """
    order = default_order(rtol) if order is None else order
    t_out, p, order, t_col = request(compiled, t_out, p, rtol, order)
    _check_directions(compiled, directions)
    ns, nd = compiled.ns, directions.size
    c0 = np.ascontiguousarray(c0, dtype=np.float64).reshape(ns)
    S0 = np.ascontiguousarray(S0, dtype=np.float64)
    if S0.shape != (ns, nd):
        raise NetdslError(f"S0 has shape {S0.shape}, expected ({ns}, {nd}): one row per "
                          "species, one column per direction")
    row = compiled.prescribe(np.asarray(fields_row, dtype=np.float64).reshape(1, compiled.nf),
                             p)[0]
    if nd == 0:         # the same steps as the driver below with no S (tested), 30 % faster
        c = np.empty((t_out.size, ns))
        steps = drivers(compiled).extrapolate(c0, row, p, t_out, rtol, atol, order, t_col,
                                              max_steps, c)
        Y_out = c[:, :, None]
    else:
        Y_out = np.empty((t_out.size, ns, 1 + nd))
        steps = _driver(compiled).extrapolate_sensitivities(
            np.concatenate([c0[:, None], S0], axis=1), row, p, t_out, rtol, atol, order,
            t_col, max_steps, directions.params, directions.inputs,
            _column_scales(p, row, directions), Y_out)
    if steps < 0:
        raise SolverError(f"sensitivity integration failed (step size underflow or "
                          f"{max_steps} steps) between t = {t_out[0]:g} and {t_out[-1]:g} year")
    return np.ascontiguousarray(Y_out[:, :, 0]), np.ascontiguousarray(Y_out[:, :, 1:])


def _row_at(compiled: CompiledSystem, fields_row, p, t: float) -> np.ndarray:
    """The input row [1, nf] at time t: the time column (if any) set, prescribed filled."""
    row = np.array(fields_row, dtype=np.float64).reshape(1, compiled.nf)
    if TIME in compiled.input_names:
        row[0, compiled.input_names.index(TIME)] = t
    return compiled.prescribe(row, p)


def _derivatives(compiled: CompiledSystem, c, row, p, directions: Directions):
    """(f [ns], J [ns, ns], ∂f/∂θ [ns, nd]) at c [ns] and row [1, nf]."""
    c = np.asarray(c, dtype=np.float64)[None]
    f_theta = np.concatenate([compiled.d_params(c, row, p)[0][:, directions.params],
                              compiled.d_inputs(c, row, p)[0][:, directions.inputs]], axis=1)
    return compiled.rates(c, row, p)[0], compiled.jacobian(c, row, p)[0], f_theta


def _wrms(G, Y, scale, rtol: float, atol: float) -> float:
    """The largest over the columns of Y = [c | S] [ns, 1 + nd] of the root mean square of
    G / (atol / scale + rtol |Y|), G = dY/dt (1 year times the rates, as the integrator
    weighs its errors)."""
    w = G / (atol / scale + rtol * np.abs(Y))
    return float(np.max(np.sqrt(np.mean(w ** 2, axis=0))))


SINGULAR_CONDITION = 1e12
"""Above this condition number of J a steady state's sensitivities are the integrated ones
(conserved moieties make J singular and the steady state depend on the initial values)."""


def _settle(compiled: CompiledSystem, c, S, fields_row, p, directions: Directions,
            rtol: float, atol: float, first_horizon: float, max_horizon: float):
    """c [ns], S [ns, nd] integrated from t = 0 to horizons growing tenfold from
    first_horizon (year) until ``_wrms`` of their rates is below 1; returns (c, S, row at the
    last horizon [1, nf], f, J, ∂f/∂θ there). A SolverError naming the largest weighted rate
    after max_horizon."""
    t, horizon = 0.0, first_horizon
    while True:
        c_t, S_t = integrate_sensitivities(compiled, c, S, fields_row, p, [t, horizon],
                                           directions, rtol=rtol, atol=atol)
        c, S, t = c_t[-1], S_t[-1], horizon
        row = _row_at(compiled, fields_row, p, t)
        f, J, f_theta = _derivatives(compiled, c, row, p, directions)
        G = np.concatenate([f[:, None], J @ S + f_theta], axis=1)
        Y = np.concatenate([c[:, None], S], axis=1)
        if _wrms(G, Y, _column_scales(p, row[0], directions), rtol, atol) < 1.0:
            return c, S, row, f, J, f_theta
        if horizon >= max_horizon:
            i = int(np.argmax(np.abs(f) / (atol + rtol * np.abs(c))))
            raise SolverError(
                f"no steady state reached by t = {t:g} year (pre-equilibration): the largest "
                f"weighted rate is d{compiled.state_names[i]}/dt = {f[i]:.3g} at "
                f"{compiled.state_names[i]} = {c[i]:.3g}")
        horizon *= 10.0


def steady_state_sensitivities(compiled: CompiledSystem, c0, S0, fields_row, p,
                               directions: Directions, *, rtol: float = 1e-8,
                               atol: float = 1e-10, first_horizon: float = 1e-2,
                               max_horizon: float = 1e8) -> tuple[np.ndarray, np.ndarray]:
    """(c [ns], S [ns, nd]) at the steady state reached from c0 [ns] (S0 [ns, nd] its
    sensitivities), as PEtab's pre-equilibration; a SolverError naming the largest rate when
    no steady state is reached.

    c is integrated to growing horizons until its weighted rates are small (``_settle``).
    A regular J then gives c polished by Newton and S = -J⁻¹ ∂f/∂θ (implicit function
    theorem), so the gradient costs one solve more than the value. A singular J
    (cond > SINGULAR_CONDITION: conserved moieties) keeps the integrated c, and S is
    integrated with it from c0, S0 until its rates are small too (c stays the one without
    S). The time column, if any, follows the integration time.
    """
    p = compiled.p_default if p is None else np.ascontiguousarray(p, dtype=np.float64)
    c0 = np.asarray(c0, dtype=np.float64).reshape(compiled.ns)
    S0 = np.asarray(S0, dtype=np.float64).reshape(compiled.ns, directions.size)
    none = Directions([], [])
    c, _, row, _, J, _ = _settle(compiled, c0, np.zeros((compiled.ns, 0)), fields_row, p,
                                 none, rtol, atol, first_horizon, max_horizon)
    if np.linalg.cond(J) > SINGULAR_CONDITION:
        if directions.size == 0:
            return c, S0
        _, S, *_ = _settle(compiled, c0, S0, fields_row, p, directions, rtol, atol,
                           first_horizon, max_horizon)
        return c, S                     # c of the value alone, so value and gradient agree
    polished, ok = newton(compiled, c[None], row, p, tol=1e-12, max_iter=50,
                          least_squares=False)
    if ok[0]:
        c = polished[0]
    _, J, f_theta = _derivatives(compiled, c, row, p, directions)
    return c, -np.linalg.solve(J, f_theta)
