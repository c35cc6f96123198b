"""Checks shared by the backends' tests, which run in different environments (fixtures)."""

from dataclasses import replace

import numpy as np
import pytest

from netdsl.meshes import tube_mesh


@pytest.fixture
def krylov_against_modified_newton():
    """`run(GrowthMechanics, displacement, pressure)` of `_krylov_against_modified_newton`."""
    return _krylov_against_modified_newton


def _krylov_against_modified_newton(GrowthMechanics, displacement, pressure: float,
                                    **options):
    """Four growth increments of a pressurised tube with solver.krylov = 0 and 10: the final
    displacements (from `displacement(mech)`) and the factorization counts of each (`options`
    go to GrowthMechanics). Kept steps
    refactor by the ratio rule alone here (factor_cost = 0), which the Krylov steps replace."""
    mesh = tube_mesh(2, 12, 2)
    theta = 1 + 0.6 * np.exp(-20 * mesh.points[:, 2] ** 2)
    runs = {}
    for krylov in (0, 10):
        mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="area",
                               rollers={"x0": 0, "y0": 1, "z0": 2, "z3": 2},
                               pressure_surface="inner", krylov=krylov, rtol=1e-12,
                               **options)
        mech.newton_options = replace(mech.newton_options, factor_cost=0)
        facts = 0
        for s in (0.25, 0.5, 0.75, 1.0):
            facts += mech.solve(1 + s * (theta - 1), pressure=pressure).factorizations
        runs[krylov] = (displacement(mech), facts)
    return runs


@pytest.fixture
def assert_homogeneous_extremes():
    """`check(extremes, Jg, theta)`: the extremes of a stress-free homogeneous growth state
    (J = Jg = Jg(θ) and θ everywhere, tr σ = 0), to round-off."""
    return _assert_homogeneous_extremes


def _assert_homogeneous_extremes(e: dict, Jg, theta: float) -> None:
    assert set(e) == {"J", "Jg", "theta", "tr_sigma"}
    for name, exact in (("J", Jg(theta)), ("Jg", Jg(theta)), ("theta", theta)):
        np.testing.assert_allclose(e[name], (exact, exact), rtol=1e-11, err_msg=name)
    assert max(abs(v) for v in e["tr_sigma"]) < 1e-9
