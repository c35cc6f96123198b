"""Equilibrium sweeps: the aneurysm network against its closed-form steady state (docs/theory.md §10.3)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import sympy as sp

from netdsl.codegen import compile_system
from netdsl.chemistry.equilibrium import sweep
from netdsl.errors import NetdslError, SolverError
from netdsl.network.functions import hill_value
from netdsl.network.odesystem import OdeSystem


def f(x):
    return hill_value(x, 1.2, 0.5)


def mmp_exact(T):
    return f(f(T)) * (1 - f(f(f(T))))


@pytest.fixture(scope="module")
def aneurysm_sweep(compiled):
    return sweep(compiled("aneurysm"), "TGFb", np.linspace(0.0, 1.0, 101), [0.0], None)


def test_closed_form_steady_state(aneurysm_sweep):
    s = aneurysm_sweep
    T = s.values
    np.testing.assert_allclose(s.column("MMP"), [mmp_exact(t) for t in T], atol=1e-8, rtol=0)
    np.testing.assert_allclose(s.column("MAPK"), [f(t) for t in T], atol=1e-8, rtol=0)
    np.testing.assert_allclose(s.column("Smad"), [f(t) for t in T], atol=1e-8, rtol=0)
    np.testing.assert_allclose(s.column("TIMP"), [f(f(t)) for t in T], atol=1e-8, rtol=0)
    assert s.column("MMP")[50] == pytest.approx(0.25, abs=1e-12)
    assert s.column("MMP")[-1] == pytest.approx(0.0, abs=1e-12)


def test_stability(aneurysm_sweep):
    assert aneurysm_sweep.stable.all()
    np.testing.assert_allclose(aneurysm_sweep.max_real_eig, -1.0)  # J is triangular, diag -1


def test_maximum_located_by_sensitivity_zero(compiled, aneurysm_sweep):
    dmmp = aneurysm_sweep.sensitivity[:, 2]
    i = np.flatnonzero((dmmp[:-1] > 0) & (dmmp[1:] <= 0))[0]
    T = aneurysm_sweep.values
    t_star = T[i] - dmmp[i] * (T[i + 1] - T[i]) / (dmmp[i + 1] - dmmp[i])
    fine = sweep(compiled("aneurysm"), "TGFb", np.linspace(T[i], T[i + 1], 201), [0.0], None,
                 c_guess=aneurysm_sweep.states[i])
    t_fine = fine.values[np.argmax(fine.column("MMP"))]
    assert abs(t_star - t_fine) < 1e-3
    assert t_fine == pytest.approx(0.487, abs=1e-3)
    assert fine.column("MMP").max() == pytest.approx(0.2502, abs=5e-5)


def test_sensitivity_matches_finite_differences(compiled, aneurysm_sweep):
    cs = compiled("aneurysm")
    h = 1e-6
    for u in (0.1, 0.487, 0.8):
        pair = sweep(cs, "TGFb", [u - h, u + h], [0.0], None)
        fd = (pair.states[1] - pair.states[0]) / (2 * h)
        mid = sweep(cs, "TGFb", [u], [0.0], None)
        np.testing.assert_allclose(mid.sensitivity[0], fd, rtol=1e-5, atol=1e-8)


def test_parameter_sweep_and_sensitivity(compiled):
    cs = compiled("aneurysm")
    h = 1e-6
    s = sweep(cs, "EC50", [0.4, 0.45, 0.5], [0.5], None)
    np.testing.assert_allclose(s.column("MMP")[-1], 0.25, atol=1e-12)
    pair = sweep(cs, "EC50", [0.45 - h, 0.45 + h], [0.5], None)
    fd = (pair.states[1] - pair.states[0]) / (2 * h)
    np.testing.assert_allclose(s.sensitivity[1], fd, rtol=1e-5, atol=1e-8)


def test_sweep_over_coordinate_acts_through_prescribed_input(compiled):
    cs = compiled("aneurysm_prescribed")  # TGFb = 0.5 exp(-|Z|^3/3)
    Z = np.array([0.5, 1.0, 1.5])
    s = sweep(cs, "Z", Z, [0.0, 0.0], None)
    tgfb = 0.5 * np.exp(-np.abs(Z) ** 3 / 3)
    np.testing.assert_allclose(s.column("MMP"), [mmp_exact(t) for t in tgfb], atol=1e-10)
    h = 1e-6
    pair = sweep(cs, "Z", [1.0 - h, 1.0 + h], [0.0, 0.0], None)
    fd = (pair.states[1] - pair.states[0]) / (2 * h)
    np.testing.assert_allclose(s.sensitivity[1], fd, rtol=1e-5, atol=1e-8)


def test_csv_columns(aneurysm_sweep, tmp_path):
    path = tmp_path / "sweep.csv"
    aneurysm_sweep.write_csv(path)
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["TGFb", "MAPK", "Smad", "MMP", "TIMP", "dMAPK/dTGFb", "dSmad/dTGFb",
                       "dMMP/dTGFb", "dTIMP/dTGFb", "stable"]
    assert len(rows) == 102
    assert float(rows[51][3]) == pytest.approx(0.25) and rows[51][-1] == "1"


def test_unknown_input_is_rejected(compiled):
    with pytest.raises(NetdslError, match="neither an input column"):
        sweep(compiled("aneurysm"), "TGF", [0.1], [0.0], None)


def test_no_steady_state_raises_with_value_and_residual(kernel_cache):
    a, u = sp.symbols("A u")
    system = OdeSystem(states=(a,), inputs=(u,), params=(), param_values=(),
                       rhs=(u + a**2,), name="no_root")  # no real steady state for u > 0
    cs = compile_system(system, kernel_cache)
    with pytest.raises(SolverError, match=r"u = 0\.3.*residual norm"):
        sweep(cs, "u", [-1.0, 0.3], [0.0], None, c_guess=[-1.0])


def test_unstable_branch_detected(kernel_cache):
    a, u = sp.symbols("A u")
    system = OdeSystem(states=(a,), inputs=(u,), params=(), param_values=(),
                       rhs=(a**2 - u,), name="fold")  # roots +-sqrt(u); +sqrt(u) is unstable
    cs = compile_system(system, kernel_cache)
    s = sweep(cs, "u", [1.0, 4.0], [0.0], None, c_guess=[1.2])
    np.testing.assert_allclose(s.states[:, 0], [1.0, 2.0])
    assert not s.stable.any()
    np.testing.assert_allclose(s.sensitivity[:, 0], [0.5, 0.25])


def test_batched_newton_solves_each_point_on_its_own(compiled, kernel_cache):
    from netdsl.chemistry.steady import newton, steady_states

    cs = compiled("aneurysm")
    tgfb = np.array([[0.1], [0.487], [0.8]])
    c = steady_states(cs, tgfb, cs.params(None))
    np.testing.assert_allclose(c[:, 2], [mmp_exact(t) for t in tgfb[:, 0]], atol=1e-10)
    alone = np.vstack([steady_states(cs, row[None], cs.params(None)) for row in tgfb])
    assert np.array_equal(c, alone)
    # a singular Jacobian (A' = u + A^2 at A = 0) ends that point unconverged where it was
    a, u = sp.symbols("A u")
    system = OdeSystem(states=(a,), inputs=(u,), params=(), param_values=(),
                       rhs=(u + a**2,), name="no_root")
    cs = compile_system(system, kernel_cache)
    x, ok = newton(cs, np.array([[0.0], [-2.0]]), np.array([[0.3], [-1.0]]), cs.params(None),
                   least_squares=False)
    assert ok.tolist() == [False, True] and x[0, 0] == 0.0
    assert x[1, 0] == pytest.approx(-1.0, abs=1e-12)
