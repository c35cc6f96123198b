"""The scikit-fem mechanics' predictor: Newton starts from u extrapolated along the growth path;
fewer iterations, the same converged answer, carried through state()/restore()."""

from dataclasses import replace

import numpy as np
from skfem import MeshTet

from netdsl.backends.skfem import GrowthMechanics

ROLLERS = {"x0": 0, "y0": 1, "z0": 2}


def cube(n=2):
    m = MeshTet.init_tensor(*[np.linspace(0, 1.0, n + 1)] * 3)
    f = m.facets[:, m.boundary_facets()].T
    c = m.p.T[f].mean(axis=1)
    sets = {ax + "0": f[np.isclose(c[:, i], 0)] for i, ax in enumerate("xyz")}
    return m.p.T.copy(), m.t.T.copy(), sets


def path(mech, points, steps):
    its, us = [], []
    x, y, z = points.T
    for s in steps:
        info = mech.solve(1 + s * (0.3 * x + 0.4 * y * z + 0.2 * z))
        its.append(info.iterations)
        us.append(mech.state()["u"])
    return its, us


def test_predictor_saves_iterations_and_keeps_the_answer():
    points, tets, sets = cube(2)
    steps = np.linspace(0.1, 1.0, 10)
    runs = {}
    for predictor in (False, True):
        mech = GrowthMechanics(points, tets, sets, rollers=ROLLERS, predictor=predictor)
        # iterations compared under the ratio rule alone (kept steps that pay would mix in
        # the saving of factorizations)
        mech.newton_options = replace(mech.newton_options, factor_cost=0)
        runs[predictor] = path(mech, points, steps)
    its_off, u_off = runs[False]
    its_on, u_on = runs[True]
    assert sum(its_on[2:]) < 0.9 * sum(its_off[2:]), (its_on, its_off)
    for a, b in zip(u_on, u_off):
        np.testing.assert_allclose(a, b, atol=1e-8 * np.abs(b).max())


def test_predictor_state_survives_a_checkpoint():
    points, tets, sets = cube(2)
    a = GrowthMechanics(points, tets, sets, rollers=ROLLERS)
    path(a, points, [0.2, 0.4])
    b = GrowthMechanics(points, tets, sets, rollers=ROLLERS)
    state = a.state()
    a.restore(state)               # as the stepper does at a checkpoint: fresh factorization
    b.restore(state)
    its_a, u_a = path(a, points, [0.6])
    its_b, u_b = path(b, points, [0.6])
    assert its_a == its_b
    np.testing.assert_allclose(u_a[0], u_b[0], rtol=0, atol=1e-12 * np.abs(u_a[0]).max())


def test_the_pressure_ramp_is_extrapolated_along_the_load_path():
    """A follower-pressure ramp at θ = 1 (thick cylinder octant): Newton starts each load step
    from u extrapolated in the pressure; far fewer iterations (measured 24 against 41 after the
    first two steps), the same states."""
    from tests.backends.load_ramp import check_ramp
    from tests.backends.skfem.test_mechanics import cylinder_octant

    points, tets, sets = cylinder_octant()

    def make(predictor):
        mech = GrowthMechanics(points, tets, sets, growth="area", predictor=predictor,
                               rollers={"x0": 0, "y0": 1, "z0": 2, "z1": 2},
                               pressure_surface="inner")
        mech.newton_options = replace(mech.newton_options, factor_cost=0)
        return mech

    check_ramp(make, len(points), np.linspace(0.01, 0.1, 10), 0.7)


def test_a_re_solved_state_keeps_the_predictor():
    from tests.backends.re_solve import check_re_solve

    points, tets, sets = cube(2)

    def make():
        mech = GrowthMechanics(points, tets, sets, rollers=ROLLERS)
        mech.newton_options = replace(mech.newton_options, factor_cost=0)
        return mech

    check_re_solve(make, points)


def test_the_predictor_follows_a_two_way_run_through_rejections_and_repeats(tmp_path,
                                                                            monkeypatch):
    """Graft case 4, coarse, time.rtol = 1e-3, to t = 1: steps rejected (h cut 4-fold),
    repeated (the end state re-solved with corrected inputs) and grown again. The driver tells
    the mechanics which solves revise the last state, so the path's last increment is always
    one step, and the extrapolated start removes most of the starting residual ‖R(u₁)‖ of the
    last converged state u₁ (measured median 0.02 of it; 0.93 when a small step after the
    first rejection was taken for a revision and froze the path's last state)."""
    from netdsl.cli.main import main
    from netdsl.mechanics import solver

    ratios = []
    predict = solver.GrowthMechanics.predict

    def logged(self, current):
        u1 = self.u                         # the last converged state
        options, start = predict(self, current)
        if start is not None:               # an extrapolated start was taken
            r1 = np.linalg.norm(self.discretization.residual(u1)[0])
            if r1 > 0:
                ratios.append(np.linalg.norm(start[0]) / r1)
        return options, start

    monkeypatch.setattr(solver.GrowthMechanics, "predict", logged)
    assert main(["simulate", "models/graft_case4.toml", "--resolution", "coarse", "--out",
                 str(tmp_path / "run"), "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3", "--set", "time.end=1",
                 "--set", "time.output_every=0.5"]) == 0
    assert len(ratios) > 20
    assert np.median(ratios) < 0.1
