"""netdsl.mechanics.newton: convergence, factorization reuse, line search and failures on small systems."""

from dataclasses import replace

import numpy as np
import pytest

from netdsl.errors import SolverError
from netdsl.mechanics.krylov import fgmres
from netdsl.mechanics.newton import FRESH, KEPT, KRYLOV, NewtonOptions, newton


class Iterate:
    """The moves of a dense test NewtonSystem on its u, du and last trial: accept, mark,
    revert."""

    def accept(self, alpha):
        self.u = self.trial
        return float(np.linalg.norm(self.u))

    def mark(self):
        self.marked = (self.u.copy(), self.du.copy())
        return float(np.linalg.norm(self.u))

    def revert(self):
        self.u, self.du = (a.copy() for a in self.marked)


class Cubic(Iterate):
    """R(u) = A u + u³ − b on a vector u (dense), admissible where `admissible(u)` holds."""

    def __init__(self, n=4, u0=None, admissible=lambda u: True):
        rng = np.random.default_rng(3)
        m = rng.normal(size=(n, n))
        self.A = m @ m.T + n * np.eye(n)
        self.b = rng.normal(size=n) * 5
        self.u = np.zeros(n) if u0 is None else np.asarray(u0, float)
        self.admissible = admissible
        self.du = np.zeros(n)
        self.factored, self.factorizations, self.K = False, 0, None
        self.kinds, self.budget = [], 20

    def R(self, u):
        return self.A @ u + u**3 - self.b

    def residual_norm(self, alpha):
        self.trial = self.u + alpha * self.du
        if not self.admissible(self.trial):
            return np.inf
        return float(np.linalg.norm(self.R(self.trial)))

    def tangent(self, u):
        return self.A + np.diag(3 * u**2)

    def direction(self, kind, forcing=None):
        self.kinds.append(kind)
        if kind == FRESH:
            self.K = self.tangent(self.u)
            self.factored, self.factorizations = True, self.factorizations + 1
        if kind == KRYLOV:
            Kinv = np.linalg.inv(self.K)
            du, _, ok = fgmres(lambda v: self.tangent(self.u) @ v, lambda v: Kinv @ v,
                               -self.R(self.u), 1e-12, self.budget)
            if not ok:
                return None
            self.du = du
        else:
            self.du = -np.linalg.solve(self.K, self.R(self.u))
        return float(np.linalg.norm(self.du))



TIGHT = NewtonOptions(rtol=1e-14, itol=1e-15, atol=1e-13)


def test_full_newton_converges_quadratically_with_one_factorization_per_iteration():
    s = Cubic()
    info = newton(s, replace(TIGHT, reuse=False))
    assert np.linalg.norm(s.R(s.u)) < 1e-12
    assert info.factorizations == info.iterations == s.factorizations
    r = info.residuals
    # quadratic: once in the basin, each residual is far below the previous one squared-scaled
    assert r[-2] < 1e-4 * r[0] and r[-1] <= max(10 * r[-2] ** 2 / r[0], 1e-12)


def test_factorization_reuse_reaches_the_same_root_with_fewer_factorizations():
    full, reused = Cubic(), Cubic()
    info_full = newton(full, replace(TIGHT, reuse=False))
    info = newton(reused, replace(TIGHT, refactor_ratio=0.5))
    np.testing.assert_allclose(reused.u, full.u, atol=1e-12)
    assert info.factorizations < info.iterations
    assert info.factorizations < info_full.factorizations + 1
    # a second solve from the converged state keeps the factorization
    reused.b = reused.b * 1.01
    again = newton(reused, replace(TIGHT, refactor_ratio=0.5))
    assert again.factorizations == 0 and np.linalg.norm(reused.R(reused.u)) < 1e-10


def test_line_search_keeps_iterates_admissible():
    # the root lies inside u > 0.5 (all components); a full first step leaves that region
    s = Cubic(n=1, u0=[3.0], admissible=lambda u: np.all(u > 0.5))
    s.A, s.b = np.array([[1.0]]), np.array([0.6 + 0.6**3])
    seen = []
    accept = s.accept
    s.accept = lambda alpha: (seen.append(s.trial.copy()), accept(alpha))[1]
    newton(s, replace(TIGHT, reuse=False))
    assert s.u[0] == pytest.approx(0.6, abs=1e-12)
    assert all(u[0] > 0.5 for u in seen)


def test_inadmissible_start_and_failed_line_search_and_too_many_iterations_raise():
    with pytest.raises(SolverError, match="invalid starting state"):
        newton(Cubic(admissible=lambda u: False), TIGHT)
    s = Cubic(n=1, u0=[1.0], admissible=lambda u: np.all(np.abs(u - 1.0) < 1e-9))
    with pytest.raises(SolverError, match="line search failed at Newton iteration 1"):
        newton(s, replace(TIGHT, reuse=False, max_line_search=3))
    with pytest.raises(SolverError, match="did not converge in 2 iterations"):
        newton(Cubic(), replace(TIGHT, max_iterations=2))


def test_a_stale_factorization_is_refreshed_when_its_line_search_fails():
    s = Cubic()
    newton(s, TIGHT)
    s.b = s.b * 1.01
    s.K = -s.K                      # a kept factorization whose step climbs
    calls, direction = [], s.direction
    s.direction = lambda kind, forcing=None: (calls.append((kind, s.u.copy())), direction(kind))[1]
    newton(s, replace(TIGHT, max_line_search=0))
    (first, u_first), (second, u_second) = calls[:2]
    assert (first, second) == (KEPT, FRESH)     # stale step rejected, then a fresh tangent
    np.testing.assert_array_equal(u_first, u_second)
    assert np.linalg.norm(s.R(s.u)) < 1e-10


def test_a_slow_kept_factor_escalates_to_krylov_steps_that_converge_like_newton():
    s = Cubic()
    newton(s, TIGHT)
    s.b = s.b * 3.0                             # far enough that the kept factor is slow
    s.kinds.clear()
    info = newton(s, replace(TIGHT, krylov=20, refactor_ratio=0.01, factor_cost=0))
    assert s.kinds[0] == KEPT and KRYLOV in s.kinds and FRESH not in s.kinds
    assert info.factorizations == 0 and np.linalg.norm(s.R(s.u)) < 1e-10
    first = s.kinds.index(KRYLOV)               # Krylov steps are Newton steps: fast decrease
    r = info.residuals[first:]
    assert r[-1] < 1e-8 * r[0] and len(r) <= 6


def test_a_krylov_solve_over_its_budget_refactors():
    s = Cubic(n=12)
    newton(s, TIGHT)
    s.b = s.b * 3.0
    s.kinds.clear()
    s.budget = 1                                # one iteration cannot solve a changed tangent
    info = newton(s, replace(TIGHT, krylov=1, refactor_ratio=0.01, factor_cost=0))
    assert FRESH in s.kinds and s.kinds.index(FRESH) == s.kinds.index(KRYLOV) + 1
    assert info.factorizations >= 1 and np.linalg.norm(s.R(s.u)) < 1e-10


class ReportingCubic(Cubic):
    """Cubic whose Krylov directions report their iteration count (`krylov_iterations`)."""

    krylov_iterations = 0

    def direction(self, kind, forcing=None):
        if kind != KRYLOV:
            return super().direction(kind)
        self.kinds.append(kind)
        Kinv = np.linalg.inv(self.K)
        du, self.krylov_iterations, ok = fgmres(lambda v: self.tangent(self.u) @ v,
                                                lambda v: Kinv @ v, -self.R(self.u), 1e-12,
                                                self.budget)
        if not ok:
            return None
        self.du = du
        return float(np.linalg.norm(self.du))


def _moved(cls, budget):
    s = cls(n=12)
    newton(s, TIGHT)
    s.b = s.b * 3.0                             # the kept factor is slow: Krylov takes 7 its
    s.kinds.clear()
    s.budget = budget
    return s


def test_a_krylov_solve_over_half_its_budget_refreshes_the_factor_next():
    s = _moved(ReportingCubic, 12)              # 7 > 12/2 iterations: going stale
    info = newton(s, replace(TIGHT, krylov=12, refactor_ratio=0.01, factor_cost=0))
    assert np.linalg.norm(s.R(s.u)) < 1e-10
    assert s.kinds[:3] == [KEPT, KRYLOV, FRESH] and info.factorizations == 1
    s = _moved(ReportingCubic, 20)              # 7 <= 20/2: Krylov steps go on
    info = newton(s, replace(TIGHT, krylov=20, refactor_ratio=0.01, factor_cost=0))
    assert FRESH not in s.kinds and info.factorizations == 0
    s = _moved(Cubic, 12)                       # a system that reports no count: as before
    info = newton(s, replace(TIGHT, krylov=12, refactor_ratio=0.01, factor_cost=0))
    assert FRESH not in s.kinds and info.factorizations == 0


class ClosingCubic(ReportingCubic):
    """Reports a slow Krylov solve (budget − 1 iterations) for every Krylov direction."""

    def direction(self, kind, forcing=None):
        step = super().direction(kind)
        if kind == KRYLOV:
            self.krylov_iterations = self.budget - 1
        return step


def test_a_slow_krylov_step_that_converges_leaves_a_fresh_factorization_for_the_next_solve():
    s = _moved(ClosingCubic, 20)
    newton(s, replace(TIGHT, krylov=20, refactor_ratio=0.01, factor_cost=0, rtol=1e-2, itol=0.0,
                       atol=0.0))
    assert s.kinds[-1] == KRYLOV and not s.factored
    s.b = s.b * 1.01
    s.kinds.clear()
    newton(s, replace(TIGHT, krylov=20, refactor_ratio=0.01, factor_cost=0))
    assert s.kinds[0] == FRESH


class StaleLinear(Cubic):
    """R(u) = A u − b with a kept factor of A/(1 − ρ): every kept step multiplies R by ρ."""

    def __init__(self, rho):
        super().__init__(n=6)
        self.K, self.factored = self.A / (1.0 - rho), True

    def R(self, u):
        return self.A @ u - self.b

    def tangent(self, u):
        return self.A


@pytest.mark.parametrize("factor_cost, factorizations", [(20, 0), (5, 1), (0, 1)])
def test_kept_steps_go_on_while_they_cost_less_than_a_factorization(factor_cost, factorizations):
    # ρ = 0.2 from ‖R‖ to 1e-10 of it: about 14 kept steps, more than 0.2 > refactor_ratio allows
    s = StaleLinear(0.2)
    opts = NewtonOptions(rtol=1e-10, itol=0.0, atol=0.0, factor_cost=factor_cost)
    info = newton(s, opts)
    assert np.linalg.norm(s.R(s.u)) <= 1e-10 * np.linalg.norm(s.b)
    assert info.factorizations == factorizations
    if factorizations == 0:
        assert info.iterations == 15 and set(s.kinds) == {KEPT}
    else:
        assert s.kinds[:2] == [KEPT, FRESH]


def test_kept_steps_slower_than_max_kept_ratio_refactor_whatever_the_cost():
    s = StaleLinear(0.6)
    info = newton(s, NewtonOptions(rtol=1e-10, itol=0.0, atol=0.0, factor_cost=1000))
    assert info.factorizations == 1 and s.kinds[:2] == [KEPT, FRESH]


@pytest.mark.parametrize("life, age, factorizations", [(1, 0, 0), (10, 0, 1), (1, 9, 1)])
def test_a_factorization_that_served_many_solves_is_cheap_to_renew(life, age, factorizations):
    # factor_cost 20 spread over the solves a factorization serves, the previous one's or the
    # current one's so far (whichever is more): 20 kept steps when both served one, 2 when
    # either served ten (then the ~14 kept steps at ρ = 0.2 do not pay)
    s = StaleLinear(0.2)
    s.factor_stats = {"age": age, "life": life}
    info = newton(s, NewtonOptions(rtol=1e-10, itol=0.0, atol=0.0, factor_cost=20))
    assert info.factorizations == factorizations
    assert s.factor_stats["age"] == (age + 1 if factorizations == 0 else 1)
    if factorizations:
        assert s.factor_stats["life"] == age + 1     # the old factor served this solve too
