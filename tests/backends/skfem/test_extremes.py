"""MechanicsSolver.extremes (scikit-fem): the extremes of the discrete solution, on patches with
an exact solution, equal the exact extremes (the lumped vertex projection does not)."""

import numpy as np
import pytest
from skfem import MeshTet

from netdsl.backend import MechanicsSolver
from netdsl.backends.skfem import GrowthMechanics

ROLLERS = {"x0": 0, "y0": 1, "z0": 2}


def cube(n=3, size=1.0):
    m = MeshTet.init_tensor(*[np.linspace(0, size, n + 1)] * 3)
    f = m.facets[:, m.boundary_facets()].T
    c = m.p.T[f].mean(axis=1)
    sets = {ax + "0": f[np.isclose(c[:, i], 0)] for i, ax in enumerate("xyz")}
    return m.p.T.copy(), m.t.T.copy(), sets


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("growth,Jg", [("line", lambda t: t), ("area", lambda t: t),
                                       ("volume", lambda t: t**3)])
def test_homogeneous_growth_extremes_are_exact(growth, Jg, order,
                                                assert_homogeneous_extremes):
    points, tets, sets = cube()
    mech = GrowthMechanics(points, tets, sets, growth=growth, rollers=ROLLERS, rtol=1e-13,
                           itol=1e-13, element_order=order)
    assert isinstance(mech, MechanicsSolver)
    theta = 1.3
    mech.solve(np.full(len(points), theta))
    assert_homogeneous_extremes(mech.extremes(), Jg, theta)


def test_linearly_varying_theta_extremes_are_exact_where_the_projection_flattens_them():
    """Line growth along Z with theta = 1 + a Z: Fg = diag(1, 1, theta(Z)) is compatible, so
    u = (0, 0, a Z²/2) (exact in P2) is stress free and J = theta(Z): extremes 1 and 1 + a."""
    points, tets, sets = cube()
    a = 0.8
    mech = GrowthMechanics(points, tets, sets, growth="line", rollers=ROLLERS, rtol=1e-13,
                           itol=1e-13, element_order=2)
    mech.solve(1 + a * points[:, 2])
    e = mech.extremes()
    for name in ("J", "Jg", "theta"):
        np.testing.assert_allclose(e[name], (1.0, 1 + a), rtol=1e-11, err_msg=name)
    assert max(abs(v) for v in e["tr_sigma"]) < 1e-9
    projected = mech.vertex_fields()["J"]           # lumped projection: corner peaks flattened
    assert projected.max() < 1 + a - 0.05 and projected.min() > 1 + 0.05
