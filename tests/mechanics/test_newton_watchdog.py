"""netdsl.mechanics.newton beyond the monotone line search: full Newton steps that raise ‖R‖
kept by the watchdog (and undone when they do not recover), the exact step made from an inexact
factorization, the round-off stop, which test ended a solve, and the unchanged path of
solves whose full steps pass the Armijo test."""

import math
from dataclasses import replace

import numpy as np
import pytest

from netdsl.errors import SolverError
from netdsl.mechanics.newton import EXACT, FRESH, NewtonOptions, newton
from tests.mechanics.test_newton import TIGHT, Cubic, Iterate


class Dense(Iterate):
    """R(u) on a vector u with its Jacobian; a FRESH direction solves with `factor(J)` (the
    Jacobian itself unless given), EXACT with the Jacobian. Records kinds and accepted u."""

    def __init__(self, R, J, u0, factor=None):
        self.R, self.J, self.factor = R, J, factor or (lambda J: J)
        self.u = np.atleast_1d(np.asarray(u0, float))
        self.du = np.zeros_like(self.u)
        self.factored, self.kinds, self.path = False, [], [self.u.copy()]

    def residual_norm(self, alpha):
        self.trial = self.u + alpha * self.du
        r = float(np.linalg.norm(self.R(self.trial)))
        return r if math.isfinite(r) else math.inf

    def direction(self, kind, forcing=None):
        self.kinds.append(kind)
        J = self.J(self.u)
        if kind == FRESH:
            self.K, self.factored = self.factor(J), True
        self.du = -np.linalg.solve(J if kind == EXACT else self.K, self.R(self.u))
        return float(np.linalg.norm(self.du))

    def accept(self, alpha):
        norm = super().accept(alpha)
        self.path.append(self.u.copy())
        return norm

    def revert(self):
        super().revert()
        self.path.append(self.u.copy())


FULL = NewtonOptions(rtol=1e-12, itol=0.0, reuse=False)


def _bend(a=6.0):
    """R = (x − a, y − x²) from (0, 0): the full step overshoots y to −a² (‖R‖ 6 → 36), and
    the next full step is exact; half a step raises ‖R‖ too (to 9.5)."""
    return Dense(lambda u: np.array([u[0] - a, u[1] - u[0] ** 2]),
                 lambda u: np.array([[1.0, 0.0], [-2 * u[0], 1.0]]), [0.0, 0.0])


def test_a_full_step_that_raises_the_residual_is_kept_when_the_next_one_reduces_it():
    s = _bend()
    info = newton(s, FULL)
    assert info.residuals == (6.0, 36.0, 0.0) and info.iterations == 2
    assert info.stop == "residual"
    np.testing.assert_array_equal(s.u, [6.0, 36.0])
    monotone = _bend()                          # the monotone line search needs 6 iterations
    info = newton(monotone, replace(FULL, watchdog=0))
    assert info.iterations == 6 and all(np.diff(info.residuals) < 0)
    np.testing.assert_allclose(monotone.u, [6.0, 36.0], rtol=1e-12)


def _atan(u0=3.0):
    """R(u) = atan(u): Newton diverges from u0 = 3 (|u| 3 → 9.5 → 124 → …, ‖R‖ → π/2), a
    quarter step lands at −0.12."""
    return Dense(lambda u: np.arctan(u), lambda u: np.diag(1.0 / (1.0 + u**2)), [u0])


@pytest.mark.parametrize("watchdog", [5, 2])
def test_the_watchdog_returns_to_the_marked_point_when_full_steps_do_not_recover(watchdog):
    s = _atan()
    info = newton(s, replace(FULL, watchdog=watchdog))
    assert abs(s.u[0]) < 1e-12 and info.stop == "residual"
    r = info.residuals
    # the tentative step and `watchdog` more full steps, all above atan(3); then the return to
    # u = 3 (its residual again) and the quarter step along the marked direction
    assert r[0] == r[watchdog + 2] == pytest.approx(math.atan(3.0), rel=1e-15)
    assert min(r[1:watchdog + 2]) > r[0]
    assert s.path[watchdog + 2][0] == 3.0
    assert s.path[watchdog + 3][0] == pytest.approx(3.0 - 0.25 * 10 * math.atan(3.0), rel=1e-14)
    assert info.iterations == watchdog + 1 + 3


def test_a_failure_after_the_watchdog_says_so():
    with pytest.raises(SolverError) as err:
        newton(_atan(), replace(FULL, max_line_search=1))
    assert str(err.value) == ("line search failed at Newton iteration 6 (|R| = 1.249e+00; no "
                              "shorter step reduced it with det F > 0); the watchdog tried full "
                              "Newton steps with rising |R| 1 time(s) and undid 1")


def test_an_inexact_factorization_is_made_exact_when_its_step_and_half_step_fail():
    # R = A u − b with a strongly nonsymmetric A and a FRESH "factorization" of its symmetric
    # part (I): ‖R‖ grows by 2 at α = 1 and by 1.12 at α = 1/2; the EXACT step solves it
    A = np.array([[1.0, 2.0], [-2.0, 1.0]])
    b = np.array([1.0, 3.0])

    def system():
        return Dense(lambda u: A @ u - b, lambda u: A, [0.0, 0.0],
                     factor=lambda J: 0.5 * (J + J.T))

    s = system()
    info = newton(s, FULL)
    assert s.kinds == [FRESH, EXACT] and info.iterations == 1 and info.factorizations == 1
    np.testing.assert_allclose(s.u, np.linalg.solve(A, b), rtol=1e-14)
    # without it, the damped steps of the inexact factor reduce ‖R‖ by 0.9 each at best
    with pytest.raises(SolverError, match="did not converge in 30 iterations"):
        newton(system(), replace(FULL, refine=0, watchdog=0))


def _floored(d):
    """R(u) = fl(u³ + 1e8) − (2 + 1e8) + d: a residual known to 1.5e-8 (the spacing of doubles
    near 1e8), never below d = 3e-9 near the root."""
    return Dense(lambda u: (u**3 + 1e8) - (2 + 1e8) + d, lambda u: np.diag(3 * u**2), [1.0])


def test_a_residual_at_round_off_stops_when_the_newton_correction_is_below_itol():
    s = _floored(3e-9)
    info = newton(s, NewtonOptions(rtol=1e-14, itol=1e-9, reuse=False))
    assert info.stop == "round-off" and info.iterations == 5
    assert info.residuals[-1] == pytest.approx(3e-9, rel=1e-6)
    # within the residual's resolution: 1.5e-8 / R'(u)
    assert abs(s.u[0] - (2 - 3e-9) ** (1 / 3)) < 1.5e-8 / (3 * s.u[0] ** 2)
    # a floor with a correction above itol·|u|: the residual, 6e-9 of the first, does not
    # halve over five more steps, which is the other round-off stop
    info = newton(_floored(6e-9), NewtonOptions(rtol=1e-14, itol=1e-9, reuse=False))
    assert info.stop == "round-off" and info.iterations == 9
    assert min(info.residuals[-5:]) == pytest.approx(6e-9, rel=1e-6)
    # a residual that cannot fall below 1e-3 of the first (R = u² + 1e-3 has no root) is a
    # failure, not a round-off stop
    no_root = Dense(lambda u: u**2 + 1e-3, lambda u: np.diag(2 * u), [1.0])
    with pytest.raises(SolverError, match="did not converge|line search failed"):
        newton(no_root, NewtonOptions(rtol=1e-14, itol=1e-9, reuse=False))


def test_each_solve_reports_the_test_that_stopped_it():
    assert newton(Cubic(), TIGHT).stop == "absolute"           # atol 1e-13 > 1e-14·‖R₀‖
    assert newton(Cubic(), replace(TIGHT, atol=0.0)).stop == "residual"
    assert newton(Cubic(), NewtonOptions(rtol=0.0, itol=1e-6, atol=0.0)).stop == "increment"
    s = Cubic()
    newton(s, TIGHT)
    assert newton(s, TIGHT) .stop == "absolute" and newton(s, TIGHT).iterations == 0


# Residual histories and direction kinds of the code before the watchdog (its full steps all
# pass the Armijo test, so nothing may change): Cubic(n=6) with b × 4.
BEFORE = {
    "full": (6, 6, None, (7.297661e+01, 4.518255e+01, 7.619807e+00, 4.825609e-01,
                          2.582002e-03, 7.711555e-08, 1.065814e-14)),
    "reuse": (11, 3, [FRESH, "kept", FRESH, "kept", "kept", "kept", "kept", FRESH, "kept",
                      "kept", "kept"],
              (7.297661e+01, 4.518255e+01, 4.280348e+01, 1.889797e+01, 5.292271e+00,
               3.176821e-01, 4.128053e-02, 3.936309e-02, 1.711297e-05, 1.559641e-08,
               1.468139e-11, 1.517720e-14)),
}


@pytest.mark.parametrize("case, opts", [("full", replace(TIGHT, reuse=False)),
                                        ("reuse", replace(TIGHT, refactor_ratio=0.5))])
def test_solves_whose_full_steps_pass_take_the_same_path_as_before(case, opts):
    s = Cubic(n=6)
    s.b = s.b * 4
    info = newton(s, opts)
    iterations, factorizations, kinds, residuals = BEFORE[case]
    assert (info.iterations, info.factorizations) == (iterations, factorizations)
    np.testing.assert_allclose(info.residuals, residuals, rtol=1e-6)
    assert kinds is None or s.kinds == kinds
