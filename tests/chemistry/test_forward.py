"""Forward sensitivities: closed forms, central differences of every column, the steady state."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from netdsl.chemistry.adaptive import integrate
from netdsl.chemistry.forward import Directions, integrate_sensitivities
from netdsl.codegen import compile_system
from netdsl.errors import NetdslError
from netdsl.network.functions import Hill
from netdsl.network.odesystem import OdeSystem

TIGHT = dict(rtol=1e-11, atol=1e-13)


def directions(params=(), inputs=()) -> Directions:
    return Directions(np.array(params, dtype=np.int64), np.array(inputs, dtype=np.int64))


@pytest.fixture(scope="module")
def decay(kernel_cache):
    A, k = sp.symbols("A k")
    return compile_system(OdeSystem(states=(A,), inputs=(), params=(k,), param_values=(2.0,),
                                    rhs=(-k * A,), name="decay"), kernel_cache)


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


def test_decay_closed_form(decay):
    t = np.linspace(0.0, 1.5, 7)
    c, S = integrate_sensitivities(decay, [3.0], [[1.0]], [], [2.0], t, directions([0]),
                                   **TIGHT)
    # S0 = 1: the initial value moves with k, so S = e^{-kt} (dc/dc0) - t c0 e^{-kt} (dc/dk)
    e = np.exp(-2.0 * t)
    np.testing.assert_allclose(c[:, 0], 3.0 * e, rtol=1e-9)
    np.testing.assert_allclose(S[:, 0, 0], e - t * 3.0 * e, rtol=1e-8, atol=1e-12)
    c0, S_none = integrate_sensitivities(decay, [3.0], np.zeros((1, 0)), [], [2.0], t,
                                         directions(), **TIGHT)
    assert S_none.shape == (7, 1, 0)
    np.testing.assert_allclose(c0[:, 0], 3.0 * e, rtol=1e-9)


def test_start_time_is_t_out_0(decay):
    c, S = integrate_sensitivities(decay, [1.0], [[0.0]], [], [2.0], [5.0, 6.0],
                                   directions([0]), **TIGHT)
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


def test_prescribed_or_time_column_is_not_a_direction(hill):
    for col, name in ((1, "S"), (2, "t")):
        with pytest.raises(NetdslError, match=f"input '{name}' is not a constant input"):
            integrate_sensitivities(hill, [0, 0, 0], np.zeros((3, 1)), [0.6, 0, 0], None,
                                    [0.0, 1.0], directions((), [col]))
