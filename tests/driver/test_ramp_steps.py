"""Load stepping of the pressure ramp and the growth increments (`netdsl.driver.equilibrium`):
the first increment throughout when every solve converges (the loads of equal steps, bit for
bit), halved increments after failures, doubled ones after easy solves (never past the first
one), and what a stuck ramp reports."""

from types import SimpleNamespace

import numpy as np
import pytest

from netdsl.backend import SolveInfo
from netdsl.driver.equilibrium import Equilibrium
from netdsl.driver.timing import Timer
from netdsl.errors import SolverError


class Reach:
    """A MechanicsSolver whose solve fails when the load (pressure, or θ's mean) moves by more
    than `reach` from the last converged one; `iterations` per converged solve."""

    def __init__(self, reach, iterations=3, stop="residual"):
        self.reach, self.iterations, self.stop = reach, iterations, stop
        self.at, self.tried, self.converged = 0.0, [], []

    def solve(self, theta, pressure, revision=False):
        load = pressure if pressure else float(np.mean(theta)) - 1.0
        self.tried.append(load)
        if abs(load - self.at) > self.reach + 1e-15:
            raise SolverError("Newton did not converge in 25 iterations")
        self.at = load
        self.converged.append(load)
        return SolveInfo(iterations=self.iterations, stop=self.stop)


def _equilibrium(solver, pressure=1.0, ramp_steps=10, max_cuts=6):
    plan = SimpleNamespace(pressure=pressure, ramp_steps=ramp_steps, max_cuts=max_cuts)
    return Equilibrium(solver, plan, Timer())


def test_a_ramp_that_converges_takes_equal_steps_with_the_loads_of_a_fixed_ramp():
    p = 0.016
    solver = Reach(1.0, iterations=8)                   # more than EASY_ITERATIONS (5)
    eq = _equilibrium(solver, pressure=p)
    eq.ramp(np.ones(3))
    assert solver.tried == [p * i / 10 for i in range(1, 11)]          # bit for bit
    assert eq.newton_total == 80 and eq.stops == {"residual": 10, "absolute": 0,
                                                  "increment": 0, "round-off": 0}


def test_easy_solves_do_not_grow_the_step_past_the_first_one():
    p = 0.016
    solver = Reach(1.0)
    _equilibrium(solver, pressure=p).ramp(np.ones(3))
    assert solver.tried == [p * i / 10 for i in range(1, 11)]


def test_a_failed_step_is_halved_and_easy_steps_grow_back():
    solver = Reach(0.03)
    _equilibrium(solver).ramp(np.ones(3))
    # 0.1 and 0.05 fail, 0.025 converges; each doubled step (0.05) then fails and is halved
    assert np.round(solver.tried[:6], 12).tolist() == [0.1, 0.05, 0.025, 0.075, 0.05, 0.1]
    assert np.round(solver.converged, 12).tolist() == np.round(
        [0.025 * i for i in range(1, 41)], 12).tolist()
    assert len(solver.tried) == 2 + 1 + 2 * 38 + 1      # the last doubled step ends at 1


def test_hard_steps_do_not_grow():
    solver = Reach(0.03, iterations=8)                  # more than EASY_ITERATIONS (5)
    _equilibrium(solver).ramp(np.ones(3))
    assert np.round(solver.tried, 12).tolist() == [0.1, 0.05] + np.round(
        [0.025 * i for i in range(1, 41)], 12).tolist()


def test_a_ramp_between_two_fractions_of_the_load():
    solver = Reach(1.0, iterations=8)
    solver.at = 1.0                                     # converged at half the load
    _equilibrium(solver, pressure=2.0, ramp_steps=4).ramp(np.ones(3), start=0.5, end=1.0)
    # ramp_steps counts steps of the whole load: half of it takes two
    assert solver.tried == [2.0 * (0.5 * 2 + 0.5 * k) / 2 for k in range(1, 3)]
    assert solver.tried == [1.5, 2.0]


def test_a_stuck_ramp_names_the_steps_the_halvings_and_the_last_step():
    with pytest.raises(SolverError) as err:
        _equilibrium(Reach(0.0005), pressure=1.0, max_cuts=3).ramp(np.ones(3))
    assert str(err.value).startswith(
        "pressure ramp stopped at 0 MPa of 1 MPa after 0 converged load steps, with the step "
        "halved 3 times (last tried 0.0125 MPa): Newton did not converge in 25 iterations; try "
        "more halvings of the load step (solver.max_cuts = 3, e.g. --set solver.max_cuts=7), "
        "smaller load steps (boundary.pressure.ramp_steps = 10")


def test_a_growth_increment_is_cut_and_grown_back_and_ends_at_the_new_theta():
    solver = Reach(0.3)
    eq = _equilibrium(solver, pressure=0.0)
    theta = np.full(3, 2.0)
    state = SimpleNamespace(theta=theta, theta_mech=np.ones(3), mech_fields=None)
    solver.vertex_fields = lambda names: {"J": np.ones(3)}
    eq.solve(state, 0.5)
    assert np.round(solver.tried, 12).tolist() == [1.0, 0.5, 0.25, 0.75, 0.5, 1.0, 0.75, 1.0]
    np.testing.assert_array_equal(state.theta_mech, theta)
    np.testing.assert_array_equal(state.mech_fields["J"], np.ones(3))
