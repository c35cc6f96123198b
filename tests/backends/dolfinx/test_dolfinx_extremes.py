"""MechanicsSolver.extremes (DOLFINx): the extremes of the discrete solution, on patches with an
exact solution, equal the exact extremes (the lumped vertex projection does not); serial and
the scikit-fem backend agree on a stressed case."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dolfinx")

from netdsl.backend import MechanicsSolver  # noqa: E402
from netdsl.backends.dolfinx import GrowthMechanics  # noqa: E402
from netdsl.meshes import graft_mesh  # noqa: E402

ROLLERS = {"x0": 0, "y0": 1, "z0": 2}


@pytest.mark.parametrize("growth,Jg", [("line", lambda t: t), ("volume", lambda t: t**3)])
def test_homogeneous_growth_extremes_are_exact(growth, Jg, assert_homogeneous_extremes):
    mesh = graft_mesh(2, 2, 3)
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth=growth,
                           rollers=ROLLERS, rtol=1e-13, itol=1e-13)
    assert isinstance(mech, MechanicsSolver)
    theta = 1.3
    mech.solve(np.full(mesh.num_vertices, theta))
    assert_homogeneous_extremes(mech.extremes(), Jg, theta)


def test_linearly_varying_theta_extremes_are_exact_where_the_projection_flattens_them():
    """Line growth along Z with theta = 1 + a Z/Lz: compatible, u_z quadratic (exact in P2),
    stress free, J = theta: extremes 1 and 1 + a."""
    mesh = graft_mesh(2, 2, 3)
    z = mesh.points[:, 2]
    a = 0.8
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="line",
                           rollers=ROLLERS, rtol=1e-13, itol=1e-13)
    mech.solve(1 + a * (z - z.min()) / np.ptp(z))
    e = mech.extremes()
    for name in ("J", "Jg", "theta"):
        np.testing.assert_allclose(e[name], (1.0, 1 + a), rtol=1e-11, err_msg=name)
    assert max(abs(v) for v in e["tr_sigma"]) < 1e-9
    projected = mech.vertex_fields()["J"]
    assert projected.max() < 1 + a - 0.02 and projected.min() > 1 + 0.02


def test_stressed_extremes_match_the_scikit_fem_backend():
    from netdsl.backends.skfem import GrowthMechanics as SkfemMechanics

    mesh = graft_mesh(2, 2, 3)
    x, y, z = mesh.points.T
    theta = 1 + 0.3 * x + 0.2 * y * z
    kw = dict(growth="line", rollers=ROLLERS, rtol=1e-12, itol=1e-12)
    ours = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, **kw)
    ours.solve(theta)
    theirs = SkfemMechanics(mesh.points, mesh.tets, mesh.boundaries, **kw)
    theirs.solve(theta)
    a, b = ours.extremes(), theirs.extremes()
    assert abs(a["tr_sigma"][1] - a["tr_sigma"][0]) > 1e-3       # really stressed
    for name in ("J", "theta", "Jg", "tr_sigma"):
        scale = max(abs(v) for v in b[name])
        # the same points (vertices and the 4-point rule of both backends)
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-9 * scale, err_msg=name)
