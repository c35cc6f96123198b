"""DOLFINx: strain energies printed from sympy into UFL (netdsl.codegen.ufl_law) give the same
stresses as the numba kernels of scikit-fem, and both backends agree on an HGO tube."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("dolfinx")

import dolfinx  # noqa: E402
import ufl  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from netdsl.backends.dolfinx import compat  # noqa: E402
from netdsl.backends.dolfinx import GrowthMechanics as DolfinxMechanics  # noqa: E402
from netdsl.backends.dolfinx.kinematics import kinematics  # noqa: E402
from netdsl.backends.skfem import GrowthMechanics as SkfemMechanics  # noqa: E402
from netdsl.mechanics import directions, laws, material  # noqa: E402
from netdsl.meshes import graft_mesh, tube_mesh  # noqa: E402

RNG = np.random.default_rng(4)
LAWS = {
    "neo-hookean": laws.neo_hookean(),
    "mooney-rivlin": laws.builtin("mooney-rivlin", c1=0.6, c2=0.25, K=3.0),
    "hgo": laws.builtin("holzapfel-gasser-ogden", c1=0.5, K=4.0, k1=2.0, k2=0.8, kappa=0.1),
    "user": laws.user_energy("mu/2*(I1 - 3) - mu*log(J) + lam/2*log(J)^2 + q*(I8 - 0.5)^2*"
                             "(I1 - 3)^2", mu=1.2, lam=2.5, q=0.3),
}


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("name", list(LAWS))
@pytest.mark.parametrize("growth", ["line", "area", "transverse"])
def test_ufl_law_stress_equals_the_numba_kernel_at_a_homogeneous_state(name, growth):
    """Both with the fibres turned by growth, a = Fg a0/|Fg a0|."""
    law = LAWS[name]
    mesh_ = graft_mesh(1, 1, 1)
    mesh = compat.create_tet_mesh(MPI.COMM_SELF, mesh_.points, mesh_.tets)
    V = compat.function_space(mesh, 1, (3,))
    V1 = compat.function_space(mesh, 1)
    H = 0.2 * RNG.standard_normal((3, 3))
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: H @ x)
    theta = dolfinx.fem.Function(V1)
    theta.x.array[:] = 1.3
    n, a, b = _unit([0.2, 0.3, 1.0]), _unit([1.0, 0.4, 0.1]), _unit([-0.3, 1.0, 0.5])
    k = kinematics(u, theta, ufl.as_vector(list(n)), growth, law,
                   ufl.as_vector(list(a)), ufl.as_vector(list(b)))
    expr = dolfinx.fem.Expression(k["P"], np.array([[0.25, 0.25, 0.25]]))
    P_ufl = expr.eval(np.array([0], np.int32)).reshape(3, 3)
    P_numba, _ = material.law_stress(law, np.eye(3) + H, a, b, theta=1.3, n=n, growth=growth)
    np.testing.assert_allclose(P_ufl, P_numba, rtol=1e-11, atol=1e-12)


def test_skfem_and_dolfinx_agree_on_an_hgo_tube_inflation():
    """Both backends on an HGO tube (±29° fibres, dispersion, tension-only switch) inflated
    and grown: `netdsl compare`'s measure, the 95th percentile of the vertex difference, is
    below 0.1 % of each field's range (the issue's criterion). Both use the same 4-point rule
    (their defaults), so they agree to the Newton tolerance, not only to quadrature error."""
    mesh = tube_mesh(1, 4, 2)
    law = laws.builtin("holzapfel-gasser-ogden", k1=1.0, kappa=0.1)
    helix = directions.parse_direction("helical:29", key="a0")
    fibres = (helix, directions.parse_direction("helical:-29", key="b0"))
    radial = directions.parse_direction("radial", key="growth.direction")
    common = dict(growth="area", direction=radial, rollers={"x0": 0, "y0": 1, "z0": 2},
                  pressure_surface="inner", law=law, fibres=fibres, element_order=1)
    sk = SkfemMechanics(mesh.points, mesh.tets, mesh.boundaries, **common)
    dx = DolfinxMechanics(mesh.points, mesh.tets, mesh.boundaries, comm=MPI.COMM_SELF,
                          **common)
    theta = 1.0 + 0.2 * mesh.points[:, 2] / 3.0
    for p in (0.004, 0.008, 0.016):
        sk.solve(np.ones(len(mesh.points)), p)
        dx.solve(np.ones(len(mesh.points)), p)
    sk.solve(theta, 0.016)
    dx.solve(theta, 0.016)
    fs, fd = sk.vertex_fields(), dx.vertex_fields()
    us, ud = fs["u"], fd["u"]
    pairs = {"u": (np.linalg.norm(us - ud, axis=1), np.linalg.norm(us, axis=1)),
             **{k: (np.abs(fs[k] - fd[k]), fs[k]) for k in ("J", "tr_sigma")}}
    for name, (diff, reference) in pairs.items():
        assert np.percentile(diff, 95) < 1e-3 * np.ptp(reference), name
        assert diff.max() < 1e-3 * np.ptp(reference), name
    r_inner = np.hypot(*(mesh.points[:, :2] + us[:, :2]).T)
    assert r_inner.max() > 0.5 * (1 + 1e-3)        # the tube did inflate
    assert math.isfinite(dx.volume()) and abs(dx.volume() - sk.volume()) < 1e-8 * sk.volume()


def test_ufl_prestretch_of_the_natural_state_at_a_homogeneous_state():
    from tests.mechanics.test_materials import FIBRE, _prestretched_state
    st = _prestretched_state()
    mesh_ = graft_mesh(1, 1, 1)
    mesh = compat.create_tet_mesh(MPI.COMM_SELF, mesh_.points, mesh_.tets)
    V = compat.function_space(mesh, 1, (3,))
    V1 = compat.function_space(mesh, 1)
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: (st["F"] - np.eye(3)) @ x)
    theta = dolfinx.fem.Function(V1)
    theta.x.array[:] = st["theta"]
    k = kinematics(u, theta, ufl.as_vector([1.0, 0.0, 0.0]), "line", FIBRE,
                   ufl.as_vector(list(st["a0"])), None,
                   (st["lam"], ufl.as_vector([0.0, 0.0, 1.0])))
    P = dolfinx.fem.Expression(k["P"], np.array([[0.25, 0.25, 0.25]]))
    np.testing.assert_allclose(P.eval(np.array([0], np.int32)).reshape(3, 3), st["P"],
                               rtol=1e-11, atol=1e-12)
