"""The DOLFINx mechanics' predictor (as the scikit-fem backend's): fewer Newton iterations along
a growth path, the same converged answer, carried through state()/restore()."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dolfinx")

from netdsl.backends.dolfinx import GrowthMechanics  # noqa: E402
from netdsl.meshes import graft_mesh  # noqa: E402

ROLLERS = {"x0": 0, "y0": 1, "z0": 2}


def path(mech, points, steps):
    its, states = [], []
    x, y, z = points.T
    for s in steps:
        its.append(mech.solve(1 + s * (0.6 * x + 0.8 * y * z + 0.2 * z)).iterations)
        states.append(mech.state()["u"])
    return its, states


def test_predictor_saves_iterations_keeps_the_answer_and_survives_a_checkpoint():
    mesh = graft_mesh(2, 2, 3)
    steps = np.linspace(0.1, 1.0, 10)
    runs = {}
    for predictor in (False, True):
        mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS,
                               predictor=predictor)
        runs[predictor] = path(mech, mesh.points, steps)
    (its_off, u_off), (its_on, u_on) = runs[False], runs[True]
    assert sum(its_on[2:]) < 0.9 * sum(its_off[2:]), (its_on, its_off)
    for a, b in zip(u_on, u_off):
        np.testing.assert_allclose(a, b, atol=1e-8 * np.abs(b).max())
    a = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS)
    path(a, mesh.points, steps[:2])
    state = a.state()
    assert "previous_u" in state
    b = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS)
    a.restore(state)
    b.restore(state)
    ia, ua = path(a, mesh.points, steps[2:3])
    ib, ub = path(b, mesh.points, steps[2:3])
    assert ia == ib
    np.testing.assert_allclose(ua[0], ub[0], rtol=0, atol=1e-12 * np.abs(ua[0]).max())


def test_the_pressure_ramp_is_extrapolated_along_the_load_path():
    """A follower-pressure ramp at θ = 1: Newton starts each load step from u extrapolated in
    the pressure (as the scikit-fem backend); fewer iterations (measured 16 against 44 after
    the first two steps), the same states."""
    from tests.backends.load_ramp import check_ramp

    mesh = graft_mesh(2, 2, 3)
    check_ramp(lambda predictor: GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries,
                                                 rollers=ROLLERS, pressure_surface="x1",
                                                 predictor=predictor),
               len(mesh.points), np.linspace(0.02, 0.2, 10), 0.8)


def test_a_re_solved_state_keeps_the_predictor():
    from dataclasses import replace

    from tests.backends.re_solve import check_re_solve

    mesh = graft_mesh(2, 2, 3)

    def make():
        mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS)
        mech.newton_options = replace(mech.newton_options, factor_cost=0)
        return mech

    check_re_solve(make, mesh.points)
