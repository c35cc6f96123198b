"""Isochoric invariants in text energies: an energy in I1bar, I4bar with a separate volumetric
part U(J) is the same law as the coupled expression in I1, I4 and J."""

import numpy as np
import pytest

from netdsl.mechanics import laws, material

SPLIT = {"energy": "c1*(I1bar - 3) + k*(I4bar - 1)^2", "volumetric": "K/2*log(J)^2",
         "c1": 0.7, "k": 0.4, "K": 30.0}
COUPLED = {"energy": "c1*(J^(-2/3)*I1 - 3) + k*(J^(-2/3)*I4 - 1)^2 + K/2*log(J)^2",
           "c1": 0.7, "k": 0.4, "K": 30.0}
F = np.array([[1.12, 0.07, -0.05], [0.02, 0.94, 0.06], [-0.04, 0.03, 1.08]])


@pytest.mark.slow                        # two new laws compiled: 11 s
@pytest.mark.parametrize("theta", [1.0, 1.3])
def test_an_isochoric_energy_with_a_volumetric_part_equals_the_coupled_expression(theta):
    split, coupled = laws.make_law(SPLIT), laws.make_law(COUPLED)
    assert split.volumetric and not coupled.volumetric
    kw = dict(a0=(0.6, 0.8, 0.0), theta=theta, n=(0.0, 0.6, 0.8), growth="area")
    P, A = material.law_stress(split, F, **kw)
    Pc, Ac = material.law_stress(coupled, F, **kw)
    np.testing.assert_allclose(P, Pc, rtol=1e-13, atol=1e-13 * np.abs(Pc).max())
    np.testing.assert_allclose(A, Ac, rtol=1e-12, atol=1e-12 * np.abs(Ac).max())


def test_the_isochoric_neo_hookean_stress_has_its_closed_form():
    """P = 2c1 J^(-2/3) (F − I1/3 F⁻ᵀ) + K ln J F⁻ᵀ + 4k (I4bar − 1) J^(-2/3) (F a⊗a −
    I4/3 F⁻ᵀ) at θ = 1."""
    a = np.array([0.6, 0.8, 0.0])
    P, _ = material.law_stress(laws.make_law(SPLIT), F, a0=a)
    J, Finv_t = np.linalg.det(F), np.linalg.inv(F).T
    I1, I4 = np.trace(F.T @ F), a @ F.T @ F @ a
    iso = J**(-2 / 3)
    expected = (2 * 0.7 * iso * (F - I1 / 3 * Finv_t) + 30.0 * np.log(J) * Finv_t
                + 4 * 0.4 * (iso * I4 - 1) * iso * (np.outer(F @ a, a) - I4 / 3 * Finv_t))
    np.testing.assert_allclose(P, expected, rtol=1e-13, atol=1e-15)


def test_the_energy_part_of_a_law_drops_only_its_volumetric_part():
    split = laws.make_law(SPLIT)
    part = split.energy_part
    assert (part.energy, part.params, part.values, part.volumetric) == (
        split.energy, split.params, split.values, "")
    assert split.mixed_problem() is None
    assert "must not read J" in laws.make_law(COUPLED | {"volumetric": "K/2*(J - 1)^2"}
                                              ).mixed_problem()
