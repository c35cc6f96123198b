"""DOLFINx: laws reading I5, I7 and the isochoric invariants, with a separate volumetric part
U(J), printed from sympy into UFL give the numba kernels' stress (`material.law_stress`) at
random deformations, fibre directions and growth, and so do their energy parts alone (the mixed
formulation's pointwise part)."""

from __future__ import annotations

import h5py  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

pytest.importorskip("dolfinx")

import dolfinx  # noqa: E402
import ufl  # noqa: E402
from mpi4py import MPI  # noqa: E402

from netdsl.backends.dolfinx import compat  # noqa: E402
from netdsl.backends.dolfinx.kinematics import kinematics  # noqa: E402
from netdsl.mechanics import laws, material  # noqa: E402
from netdsl.meshes import graft_mesh  # noqa: E402

RNG = np.random.default_rng(30)
LAWS = {
    "isochoric": laws.make_law({
        "energy": "c1*(I1bar - 3) + c2*(I2bar - 3) + k1*(I5 - I4^2) + k2*(I7 - I6^2)"
                  " + q*I8bar*(I1bar - 3)",
        "volumetric": "K/2*log(J)^2", "c1": 0.4, "c2": 0.15, "k1": 0.7, "k2": 0.3, "q": 0.2,
        "K": 50.0}),
    "fibre-bar": laws.make_law({
        "energy": "c1*(I1bar - 3) + k1/(2*k2)*(exp(k2*(I4bar - 1)^2) - 1)"
                  " + k1*(I6bar - 1)^2*(I7bar - I6bar^2 + 1)",
        "volumetric": "K/4*(J^2 - 1 - 2*log(J))", "c1": 0.5, "k1": 1.2, "k2": 0.9,
        "K": 20.0}),
}


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _ufl_stress(law, growth):
    """stress(H, θ, n, a, b) -> the UFL P (3x3) at u = H·X with uniform θ, on one tet: one
    compiled expression, the state in Constants."""
    mesh_ = graft_mesh(1, 1, 1)
    mesh = compat.create_tet_mesh(MPI.COMM_SELF, mesh_.points, mesh_.tets)
    H, n, a, b = (dolfinx.fem.Constant(mesh, np.zeros(shape))
                  for shape in ((3, 3), 3, 3, 3))
    theta = dolfinx.fem.Constant(mesh, 1.0)
    u = H * ufl.SpatialCoordinate(mesh)
    k = kinematics(u, theta, n, growth, law, a, b)
    expr = dolfinx.fem.Expression(k["P"], np.array([[0.25, 0.25, 0.25]]))

    def stress(*values):
        for constant, value in zip((H, theta, n, a, b), values):
            constant.value = value
        return expr.eval(np.array([0], np.int32)).reshape(3, 3)
    return stress


@pytest.mark.parametrize("volumetric", [True, False])
@pytest.mark.parametrize("growth", ["line", "area", "transverse"])
@pytest.mark.parametrize("name", list(LAWS))
def test_ufl_stress_of_new_invariants_equals_the_numba_kernel(name, growth, volumetric):
    law = LAWS[name] if volumetric else LAWS[name].energy_part
    stress = _ufl_stress(law, growth)
    for _ in range(4):
        H = 0.25 * RNG.standard_normal((3, 3))
        theta = float(RNG.uniform(0.8, 1.4))
        n, a, b = (_unit(RNG.standard_normal(3)) for _ in range(3))
        P_ufl = stress(H, theta, n, a, b)
        P_numba, _ = material.law_stress(law, np.eye(3) + H, a, b, theta=theta,
                                         n=n, growth=growth)
        assert np.abs(P_numba).max() > 0.05                # a real, non-trivial stress
        np.testing.assert_allclose(P_ufl, P_numba, rtol=1e-10, atol=1e-11 * law.values[-1])


def test_the_volumetric_part_changes_the_ufl_stress_by_U_prime_J_F_inverse_transpose():
    """P(with U) − P(without U) = Jg U'(Je) Je F⁻ᵀ, here without growth (θ = 1)."""
    law = LAWS["isochoric"]
    H = 0.2 * RNG.standard_normal((3, 3))
    n, a, b = (_unit(RNG.standard_normal(3)) for _ in range(3))
    with_u = _ufl_stress(law, "line")(H, 1.0, n, a, b)
    without = _ufl_stress(law.energy_part, "line")(H, 1.0, n, a, b)
    F = np.eye(3) + H
    J = np.linalg.det(F)
    dU = material.volumetric_derivatives(law, np.array([J]))[1, 0]
    np.testing.assert_allclose(with_u - without, dU * J * np.linalg.inv(F).T, rtol=1e-10,
                               atol=1e-12)
