"""Forward sensitivities: closed forms, central differences of every column, the steady state."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from netdsl.chemistry.adaptive import integrate
from netdsl.chemistry.forward import (Directions, integrate_sensitivities,
                                     steady_state_sensitivities)
from netdsl.codegen import compile_system
from netdsl.errors import NetdslError, SolverError
from netdsl.network.functions import Hill
from netdsl.network.odesystem import OdeSystem

TIGHT = dict(rtol=1e-11, atol=1e-13)


def directions(params=(), inputs=()) -> Directions:
    return Directions(np.array(params, dtype=np.int64), np.array(inputs, dtype=np.int64))


@pytest.fixture(scope="module")
def supply(kernel_cache):
    """-> A @ q, A -> @ k: a decay for q = 0, a steady state q/k, growth without bound for
    k <= 0."""
    A, q, k = sp.symbols("A q k")
    return compile_system(OdeSystem(states=(A,), inputs=(), params=(q, k),
                                    param_values=(3.0, 4.0), rhs=(q - k * A,), name="supply"),
                          kernel_cache)


def hill_network() -> OdeSystem:
    """A Hill rule, a constant input u, a prescribed species S = a u exp(-t) and the time."""
    A, B, C, u, S, t = sp.symbols("A B C u S t")
    k1, k2, kd, n, E, a, w = sp.symbols("k1 k2 kd n EC50 a w")
    return OdeSystem(
        states=(A, B, C), inputs=(u, S, t), params=(k1, k2, kd, n, E, a, w),
        param_values=(1.5, 2.0, 0.8, 1.4, 0.5, 0.7, 0.9),
        rhs=(k1 * u - kd * A - k2 * A * B + 0.3 * S,
             w * Hill(A, n, E) - kd * B,
             k2 * A * B - kd * C * (1 + S)),
        prescribed={S: a * u * sp.exp(-t)}, name="hill_forward")


@pytest.fixture(scope="module")
def hill(kernel_cache):
    return compile_system(hill_network(), kernel_cache)


def test_decay_closed_form(supply):
    t = np.linspace(0.0, 1.5, 7)
    c, S = integrate_sensitivities(supply, [3.0], [[1.0]], [], [0.0, 2.0], t, directions([1]),
                                   **TIGHT)
    # S0 = 1: the initial value moves with k, so S = e^{-kt} (dc/dc0) - t c0 e^{-kt} (dc/dk)
    e = np.exp(-2.0 * t)
    np.testing.assert_allclose(c[:, 0], 3.0 * e, rtol=1e-9)
    np.testing.assert_allclose(S[:, 0, 0], e - t * 3.0 * e, rtol=1e-8, atol=1e-12)
    c0, S_none = integrate_sensitivities(supply, [3.0], np.zeros((1, 0)), [], [0.0, 2.0], t,
                                         directions(), **TIGHT)
    assert S_none.shape == (7, 1, 0)
    np.testing.assert_allclose(c0[:, 0], 3.0 * e, rtol=1e-9)


def test_start_time_is_t_out_0(supply):
    c, S = integrate_sensitivities(supply, [1.0], [[0.0]], [], [0.0, 2.0], [5.0, 6.0],
                                   directions([1]), **TIGHT)
    assert c[0, 0] == 1.0 and S[0, 0, 0] == 0.0
    assert c[1, 0] == pytest.approx(np.exp(-2.0), rel=1e-9)
    assert S[1, 0, 0] == pytest.approx(-np.exp(-2.0), rel=1e-8)


def _hill_run(cs, theta, c0, S0, t, dirs, **tol):
    """c [nt, ns] with the parameters and inputs of θ (the directions' order) set."""
    p = cs.p_default.copy()
    row = np.array([0.6, 0.0, 0.0])
    kp = len(dirs.params)
    p[dirs.params] = theta[:kp]
    row[dirs.inputs] = theta[kp:]
    return integrate_sensitivities(cs, c0, S0, row, p, t, dirs, **tol)


def test_every_column_against_central_differences(hill):
    """Every parameter and the input u, with initial values that move with θ (c0 + S0 Δθ):
    a fourth-order central difference of c against S, relative error < 1e-6 per column."""
    dirs = directions(range(7), [0])
    theta0 = np.append(hill.p_default, 0.6)
    t = np.linspace(0.0, 2.0, 9)
    rng = np.random.default_rng(1)
    c0 = np.array([0.2, 0.1, 0.05])
    S0 = rng.uniform(-0.2, 0.2, (3, 8))
    _, S = _hill_run(hill, theta0, c0, S0, t, dirs, **TIGHT)
    for j in range(8):
        h = 1e-2 * abs(theta0[j])

        def c_at(step):
            theta = theta0.copy()
            theta[j] += step
            return _hill_run(hill, theta, c0 + S0[:, j] * step, S0, t, dirs, **TIGHT)[0]

        fd = (8 * (c_at(h) - c_at(-h)) - (c_at(2 * h) - c_at(-2 * h))) / (12 * h)
        err = np.linalg.norm(S[:, :, j] - fd) / np.linalg.norm(fd)
        assert err < 1e-6, (j, err)


def test_trajectory_matches_the_adaptive_integrator(hill):
    t = np.linspace(0.0, 3.0, 13)
    c0 = np.array([0.2, 0.1, 0.05])
    row = hill.prescribe(np.array([[0.6, 0.0, 0.0]]))[0]
    ref = integrate(hill, c0, row, None, t, rtol=1e-11, atol=1e-13)
    for dirs in (directions(), directions(range(7), [0])):
        c, _ = integrate_sensitivities(hill, c0, np.zeros((3, dirs.size)), row,
                                       hill.p_default, t, dirs, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(c, ref, rtol=1e-8, atol=1e-11)


def test_without_directions_it_is_the_adaptive_integrator(hill):
    t = np.linspace(0.0, 3.0, 13)
    c0 = np.array([0.2, 0.1, 0.05])
    row = hill.prescribe(np.array([[0.6, 0.0, 0.0]]))[0]
    for rtol, order in ((1e-6, 6), (1e-8, 8)):
        c, _ = integrate_sensitivities(hill, c0, np.zeros((3, 0)), row, None, t, directions(),
                                       rtol=rtol, atol=1e-3 * rtol)
        ref = integrate(hill, c0, row, None, t, rtol=rtol, atol=1e-3 * rtol, order=order)
        assert np.array_equal(c, ref)


def test_sensitivities_ride_on_the_steps_of_the_value(hill):
    """With u = 0 and A(0) = 0, A stays 0 and the directions k1, n, EC50 have ∂f/∂θ = 0: S
    stays 0, its error too, and c is bitwise the value's c (the driver with S and the one
    without take the same steps)."""
    t = np.linspace(0.0, 3.0, 13)
    c0 = np.array([0.0, 0.4, 0.3])
    row = [0.0, 0.0, 0.0]
    value, _ = integrate_sensitivities(hill, c0, np.zeros((3, 0)), row, None, t, directions())
    c, S = integrate_sensitivities(hill, c0, np.zeros((3, 3)), row, None, t,
                                   directions([0, 3, 4]))
    assert np.array_equal(c, value) and not S.any()
    assert c[-1, 1] == pytest.approx(0.4 * np.exp(-0.8 * 3.0), rel=1e-7)


def test_bad_directions_and_initial_sensitivities_are_refused(hill):
    with pytest.raises(NetdslError, match=r"parameter index 7 out of range 0\.\.6"):
        integrate_sensitivities(hill, [0, 0, 0], np.zeros((3, 1)), [0.6, 0, 0], None,
                                [0.0, 1.0], directions([7]))
    with pytest.raises(NetdslError, match=r"S0 has shape \(3, 2\), expected \(3, 1\)"):
        integrate_sensitivities(hill, [0, 0, 0], np.zeros((3, 2)), [0.6, 0, 0], None,
                                [0.0, 1.0], directions([0]))


def test_prescribed_or_time_column_is_not_a_direction(hill):
    for col, name in ((1, "S"), (2, "t")):
        with pytest.raises(NetdslError, match=f"input '{name}' is not a constant input"):
            integrate_sensitivities(hill, [0, 0, 0], np.zeros((3, 1)), [0.6, 0, 0], None,
                                    [0.0, 1.0], directions((), [col]))


@pytest.fixture(scope="module")
def exchange(kernel_cache):
    """A <-> B at kf, kr: A + B is conserved, J is singular."""
    A, B, kf, kr = sp.symbols("A B kf kr")
    return compile_system(OdeSystem(states=(A, B), inputs=(), params=(kf, kr),
                                    param_values=(2.0, 0.5), rhs=(-kf * A + kr * B,
                                                                  kf * A - kr * B),
                                    name="exchange"), kernel_cache)


def test_steady_state_with_a_conserved_moiety(exchange):
    """A* = kr T/(kf + kr), T = A0 + B0; with A0 moving with kf (S0 = e_A) the initial
    values enter: dA*/dkf = -kr T/(kf + kr)² + kr/(kf + kr) (the IFT alone is singular)."""
    kf, kr, total = 2.0, 0.5, 1.5
    c, S = steady_state_sensitivities(exchange, [1.0, 0.5], [[1.0, 0.0], [0.0, 0.0]], [],
                                      None, directions([0, 1]), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(c, [kr * total / (kf + kr), kf * total / (kf + kr)],
                               rtol=1e-9)
    dA = [-kr * total / (kf + kr) ** 2 + kr / (kf + kr), kf * total / (kf + kr) ** 2]
    np.testing.assert_allclose(S, [dA, [1.0 - dA[0], -dA[1]]], rtol=1e-8, atol=1e-10)


def test_steady_state_by_the_implicit_function_theorem(supply):
    """A* = q/k whatever the start, dA*/dq = 1/k, dA*/dk = -q/k²."""
    c, S = steady_state_sensitivities(supply, [10.0], [[5.0, 5.0]], [], None,
                                      directions([0, 1]))
    assert c[0] == pytest.approx(0.75, rel=1e-13)
    np.testing.assert_allclose(S[0], [0.25, -3.0 / 16.0], rtol=1e-12)


def test_steady_state_of_the_hill_network_against_central_differences(hill):
    dirs = directions(range(7), [0])
    theta0 = np.append(hill.p_default, 0.6)
    c0 = np.array([0.2, 0.1, 0.05])

    def run(theta):
        p = theta[:7].copy()
        return steady_state_sensitivities(hill, c0, np.zeros((3, 8)), [theta[7], 0.0, 0.0],
                                          p, dirs, rtol=1e-10, atol=1e-12)

    c, S = run(theta0)
    value_only = steady_state_sensitivities(hill, c0, np.zeros((3, 0)), [0.6, 0.0, 0.0], None,
                                            directions(), rtol=1e-10, atol=1e-12)[0]
    np.testing.assert_allclose(value_only, c, rtol=1e-12)   # the objective's value agrees
    for j in range(8):
        h = 1e-3 * theta0[j]
        up, down = theta0.copy(), theta0.copy()
        up[j] += h
        down[j] -= h
        fd = (run(up)[0] - run(down)[0]) / (2 * h)
        np.testing.assert_allclose(S[:, j], fd, rtol=1e-5, atol=1e-9)


def test_no_steady_state_names_the_largest_rate(supply):
    with pytest.raises(SolverError, match=r"no steady state reached by t = 10000 year "
                                          r"\(pre-equilibration\): the largest weighted rate "
                                          r"is dA/dt = 3 at A = 3e\+04"):
        steady_state_sensitivities(supply, [1.0], np.zeros((1, 1)), [], [3.0, 0.0],
                                   directions([0]), max_horizon=1e4)


def test_blow_up_is_a_solver_error(supply):
    with pytest.raises(SolverError, match=r"sensitivity integration failed \(step size "
                                          r"underflow or 1000000 steps\) between t = 0 and "
                                          r"1000 year"):
        integrate_sensitivities(supply, [1.0], np.zeros((1, 1)), [], [0.0, -1.0],
                                [0.0, 1000.0], directions([1]))   # A = e^t overflows


def test_stiff_network_against_central_differences(kernel_cache):
    """Rate constants from 1e-3 to 1e6 (the stiff system of tests/conftest.py, parametrized):
    θ_j S[:, j] against a central difference in ln θ_j, within 1e-6 of each species' scale."""
    A, B, C = sp.symbols("A B C")
    q, k1, k2, k3 = sp.symbols("q k1 k2 k3")
    cs = compile_system(OdeSystem(states=(A, B, C), inputs=(), params=(q, k1, k2, k3),
                                  param_values=(1.0, 1e6, 1e2, 1e-3),
                                  rhs=(q - k1 * A, k1 * A - 2 * k2 * B**2, k2 * B**2 - k3 * C),
                                  name="stiff_forward"), kernel_cache)
    t = np.array([0.0, 0.01, 0.1, 1.0, 10.0])
    c0 = np.array([0.0, 0.05, 1.0])

    def run(p, dirs):
        return integrate_sensitivities(cs, c0, np.zeros((3, dirs.size)), [], p, t, dirs,
                                       **TIGHT)

    c, S = run(None, directions(range(4)))
    scale = np.abs(c).max(axis=0)
    for j in range(4):
        def c_at(step):
            p = cs.p_default.copy()
            p[j] *= np.exp(step)
            return run(p, directions())[0]

        fd = (8 * (c_at(1e-2) - c_at(-1e-2)) - (c_at(2e-2) - c_at(-2e-2))) / 12e-2
        err = np.abs(cs.p_default[j] * S[:, :, j] - fd).max(axis=0) / scale
        assert err.max() < 1e-6, (j, err)
