"""The symbolic law and its compiled kernels (netdsl.mechanics.material)."""

import numpy as np
import pytest
import sympy as sp

from netdsl.mechanics import material

C1, K = 1.6667, 1.0
RNG = np.random.default_rng(0)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("growth", material.GROWTH_KINDS)
def test_growth_inverse_and_determinant(growth):
    theta = sp.Symbol("theta", positive=True)
    n = sp.Matrix([sp.Rational(2, 7), sp.Rational(3, 7), sp.Rational(6, 7)])   # unit
    Fg, Jg = material.growth_tensor(growth, theta, n)
    assert sp.simplify(material.growth_inverse(growth, theta, n) - Fg.inv()) == sp.zeros(3, 3)
    assert sp.simplify(Fg.det() - Jg) == 0
    assert sp.simplify(Jg - {"line": theta, "area": theta, "volume": theta**3,
                             "transverse": theta**2}[growth]) == 0


@pytest.mark.parametrize("growth", material.GROWTH_KINDS)
def test_compiled_stress_matches_sympy_derivative_of_psi(growth):
    ex = material.constitutive_expressions(growth)
    F = np.eye(3) + 0.2 * RNG.standard_normal((3, 3))
    theta, n = 1.7, _unit([0.3, -0.5, 0.8])
    subs = {ex["theta"]: theta, ex["c1"]: C1, ex["K"]: K}
    subs.update({ex["F"][i, j]: F[i, j] for i in range(3) for j in range(3)})
    subs.update({ex["n"][i]: n[i] for i in range(3)})
    P_sym = np.array(ex["P"].evalf(subs=subs), dtype=float)
    P, _ = material.first_piola(F, theta, n, growth, C1, K)
    np.testing.assert_allclose(P, P_sym, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("growth", material.GROWTH_KINDS)
def test_tangent_matches_central_differences(growth):
    F = np.eye(3) + 0.3 * RNG.standard_normal((3, 3))
    if np.linalg.det(F) <= 0:
        F[0] *= -1
    theta, n, h = 1.4, _unit([1.0, 2.0, 2.0]), 1e-6
    _, A = material.first_piola(F, theta, n, growth, C1, K)
    for k in range(3):
        for l in range(3):
            dF = np.zeros((3, 3))
            dF[k, l] = h
            Pp, _ = material.first_piola(F + dF, theta, n, growth, C1, K)
            Pm, _ = material.first_piola(F - dF, theta, n, growth, C1, K)
            np.testing.assert_allclose(A[:, :, k, l], (Pp - Pm) / (2 * h), atol=1e-7)


@pytest.mark.parametrize("growth", material.GROWTH_KINDS)
def test_stress_free_when_f_equals_fg(growth):
    theta, n = 2.3, _unit([0.0, 0.6, 0.8])
    ex = material.constitutive_expressions(growth)
    Fg = np.array(ex["Fg"].subs({ex["theta"]: theta, **{ex["n"][i]: n[i] for i in range(3)}}),
                  dtype=float)
    P, _ = material.first_piola(Fg, theta, n, growth, C1, K)
    assert np.abs(P).max() < 1e-13


def test_small_strain_limit_is_linear_elasticity_with_lambda_k_mu_2c1():
    eps = 1e-7
    H = RNG.standard_normal((3, 3))
    P, A = material.first_piola(np.eye(3) + eps * H, 1.0, [0, 0, 1], "line", C1, K)
    e = 0.5 * (H + H.T)
    lin = K * np.trace(e) * np.eye(3) + 2 * (2 * C1) * e
    np.testing.assert_allclose(P / eps, lin, rtol=1e-5, atol=1e-5)
    I = np.eye(3)
    A0 = (K * np.einsum("ij,kl->ijkl", I, I)
          + 2 * C1 * (np.einsum("ik,jl->ijkl", I, I) + np.einsum("il,jk->ijkl", I, I)))
    _, A_id = material.first_piola(I, 1.0, [0, 0, 1], "line", C1, K)
    np.testing.assert_allclose(A_id, A0, atol=1e-12)


def test_cauchy_is_symmetric():
    F = np.eye(3) + 0.2 * RNG.standard_normal((3, 3))
    P, _ = material.first_piola(F, 1.5, _unit([1, 1, 0]), "area", C1, K)
    s = material.cauchy(F, P)
    np.testing.assert_allclose(s, s.T, atol=1e-12)
