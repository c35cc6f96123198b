"""netdsl.mechanics.solver on a toy `Discretization` (what a new backend supplies, nothing else):
the nonlinear springs R(u) = A u + u³ − θ f at n points with θ the vertex growth field. Newton
converges, the predictor starts closer along a growth path, a failed solve keeps the last
converged state, a checkpoint continues exactly, and extremes and fields come from the
discretization's values."""

import numpy as np
import pytest
import scipy.linalg as sla

from netdsl.errors import SolverError
from netdsl.mechanics import solver
from netdsl.mechanics.linear import LinearRecord
from netdsl.mechanics.newton import FRESH

N = 12


class Springs:
    """A `solver.Discretization` of n coupled cubic springs (dense numpy)."""

    has_pressure = False

    def __init__(self):
        self.linear = LinearRecord("lu")
        self.A = 2 * np.eye(N) - np.eye(N, k=1) - np.eye(N, k=-1) + 0.1 * np.eye(N)
        self.f = np.linspace(0.5, 1.5, N)
        self.theta = np.ones(N)
        self._lu = None

    def zero(self):
        return np.zeros(N)

    def set_loads(self, theta, pressure):
        self.theta = theta

    def residual(self, u):
        return self.A @ u + u**3 - self.theta * self.f, True

    def tangent(self, u, kind):
        return self.A + np.diag(3 * u**2)

    def direction(self, kind, K, R, options, forcing=None):
        if kind == FRESH or self._lu is None:
            self._lu = sla.lu_factor(K)
        return -sla.lu_solve(self._lu, R), 0

    def norm(self, v):
        return float(np.linalg.norm(v))

    def save(self, u):
        return {"u": u.copy()}

    def load(self, state, key):
        return np.asarray(state[key], float).copy()

    def vertex_fields(self, u, names):
        q = np.zeros((N, 10))
        q[:, 0] = 1 + u
        return {"u": np.stack([u, 0 * u, 0 * u], axis=1), **solver.split_columns(q)}

    def point_values(self, u):
        return np.stack([1 + u, self.theta, self.theta, u**3], axis=1)

    def reduce(self, lo, hi):
        return lo, hi

    def volume(self, u):
        return float(np.sum(1 + u))


def _springs(**options) -> solver.GrowthMechanics:
    setup = solver.setup(np.eye(3), atol=0.0, rtol=1e-13, itol=1e-16,
                         max_iterations=100, **options)
    return solver.GrowthMechanics(Springs(), setup, N)


def _path(s):
    return 1 + s * np.linspace(0.0, 1.0, N) ** 2


def test_newton_reaches_the_equilibrium_of_the_springs():
    mech = _springs()
    info = mech.solve(_path(1.0))
    R, _ = mech.discretization.residual(mech.u)
    assert np.linalg.norm(R) <= 1e-13 * info.residuals[0]
    assert info.factorizations >= 1 and info.iterations >= 3
    assert mech.volume() == pytest.approx(N + mech.u.sum(), rel=1e-15)
    assert mech.vertex_fields()["J"] == pytest.approx(1 + mech.u, rel=1e-15)


def test_the_predictor_starts_closer_along_the_growth_path():
    starts = {}
    for predictor in (False, True):
        mech = _springs(predictor=predictor)
        for s in (0.2, 0.4, 0.6):
            mech.solve(_path(s))
        starts[predictor] = mech.solve(_path(0.8)).residuals[0]
    assert starts[True] < 0.05 * starts[False], starts


def test_a_failed_solve_keeps_the_last_converged_state_and_a_checkpoint_continues_it():
    mech = _springs()
    for s in (0.3, 0.6):
        mech.solve(_path(s))
    u, state = mech.u.copy(), mech.state()
    assert set(state) == {"u", "theta", "pressure"} | {   # and the two states before
        f"{k}_{v}" for k in ("previous", "previous2") for v in ("u", "theta", "pressure")}
    bad = _path(0.9)
    bad[3] = -1.0
    with pytest.raises(SolverError, match="theta"):
        mech.solve(bad)
    np.testing.assert_array_equal(mech.u, u)
    np.testing.assert_array_equal(mech.theta, _path(0.6))
    other = _springs()
    other.restore(state)
    assert mech.factored and not other.factored     # a restored solver factors afresh
    a, b = mech.solve(_path(0.9)), other.solve(_path(0.9))
    assert a.residuals[0] == b.residuals[0]       # the same predicted start
    assert b.factorizations >= 1
    np.testing.assert_allclose(other.u, mech.u, rtol=1e-12)


def test_extremes_are_the_min_and_max_of_the_point_values():
    mech = _springs()
    mech.solve(_path(1.0))
    e = mech.extremes()
    assert set(e) == set(solver.EXTREMES)
    assert e["J"] == (1 + mech.u.min(), 1 + mech.u.max())
    assert e["theta"] == (1.0, 2.0)
