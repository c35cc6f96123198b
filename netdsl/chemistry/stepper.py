"""One backward-Euler step for many independent points (what the finite-element driver calls)."""

from __future__ import annotations

import numpy as np

from netdsl.chemistry.drivers import drivers
from netdsl.chemistry.points import over_points
from netdsl.codegen import CompiledSystem
from netdsl.errors import SolverError


def step_points(kernels: CompiledSystem, c, fields, p, dt: float, *, rtol: float = 1e-10,
                atol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """c_new [N, ns] solving c_new = c + dt rates(c_new, fields, p) at every point.

    c [N, ns] at the start of the step, fields [N, nf] (prescribed columns already filled),
    p [np], dt in year. Newton on the analytic Jacobian, projected onto c >= 0 for species that
    start >= 0 and damped when the residual grows (``_drivers_src.be_step`` with the rules of
    ``netdsl.chemistry.damping``). Raises SolverError naming the first point whose Newton
    iteration failed.
    """
    c = np.ascontiguousarray(c, dtype=np.float64)
    fields = np.ascontiguousarray(fields, dtype=np.float64).reshape(c.shape[0], kernels.nf)
    p = kernels.p_default if p is None else np.ascontiguousarray(p, dtype=np.float64)
    c_new = np.empty_like(c)
    failed = over_points(drivers(kernels).be_step, c.shape[0], c, fields, p, float(dt), rtol,
                         atol, max_iter, c_new)
    if failed >= 0:
        raise SolverError(
            f"backward Euler Newton did not converge at point {failed} (dt = {dt:g} year, "
            f"c = {c[failed].tolist()}, fields = {fields[failed].tolist()}) after {max_iter} "
            "iterations")
    return c_new
