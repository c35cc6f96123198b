"""Shared helpers: run a Network with netdsl's well-mixed integrator, an SBML text with roadrunner."""

from __future__ import annotations

import numpy as np


def run_netdsl(network, t_end: float, dt: float, inputs: dict | None = None,
               params: dict | None = None, rtol: float = 1e-10):
    """(t, {column: values}) of `netdsl simulate` on a Network (columns as the CSV names them)."""
    from netdsl.chemistry.wellmixed import simulate_well_mixed
    from netdsl.codegen import compile_system
    from netdsl.formats import output_columns

    inputs = inputs or {}
    system = network.to_ode_system(params or {}).with_fixed_inputs(inputs)
    compiled = compile_system(system)
    t, c = simulate_well_mixed(compiled, np.array(system.initial, float),
                               system.input_row(inputs), np.array(system.param_values),
                               t_end, dt, rtol=rtol, atol=rtol * 1e-3)
    names, c = output_columns(network, system, c, t, system.input_row(inputs))
    return t, {n: c[:, i] for i, n in enumerate(names)}


def run_roadrunner(sbml: str, t: np.ndarray, selections: list[str]):
    """{selection: values} at times t from libroadrunner (CVODE, tight tolerances)."""
    import roadrunner                 # a test dependency: missing is a failure, not a skip
    rr = roadrunner.RoadRunner(sbml)
    rr.integrator.relative_tolerance = 1e-11
    rr.integrator.absolute_tolerance = 1e-14
    rr.timeCourseSelections = ["time"] + selections
    out = rr.simulate(float(t[0]), float(t[-1]), len(t))
    return {s: np.asarray(out[:, i + 1]) for i, s in enumerate(selections)}


def assert_close_to_peak(a: np.ndarray, b: np.ndarray, name: str, tol: float = 1e-6):
    peak = max(np.max(np.abs(b)), 1e-12)
    dev = np.max(np.abs(a - b))
    assert dev <= tol * peak, f"{name}: max deviation {dev:.3g} vs peak {peak:.3g}"


def antimony_sbml(text: str) -> str:
    import antimony
    antimony.clearPreviousLoads()
    if antimony.loadAntimonyString(text) < 0:
        raise AssertionError(antimony.getLastError())
    return antimony.getSBMLString(antimony.getMainModuleName())
