"""The iterative linear solver's reuse policy, the auto choice and the inexact Newton forcing."""

import numpy as np
import pytest
import scipy.sparse as sps

from netdsl.errors import SolverError
from netdsl.mechanics import linear
from netdsl.mechanics.newton import forcing


class JacobiCG:
    """A toy backend: CG preconditioned by the diagonal of the matrix of the last build."""

    def __init__(self):
        self.inverse_diagonal = None

    def build(self, K):
        self.inverse_diagonal = 1.0 / K.diagonal()

    def krylov(self, K, b, rtol, maxiter):
        x, r = np.zeros_like(b), b.copy()
        z = self.inverse_diagonal * r
        p, rz = z.copy(), r @ z
        for its in range(1, maxiter + 1):
            q = K @ p
            a = rz / (p @ q)
            x += a * p
            r -= a * q
            if np.linalg.norm(r) <= rtol * np.linalg.norm(b):
                return x, its, True
            z = self.inverse_diagonal * r
            rz, rz_old = r @ z, rz
            p = z + (rz / rz_old) * p
        return x, maxiter, False


def test_the_preconditioner_is_kept_while_it_works_and_rebuilt_when_it_does_not():
    n = 200
    toy = JacobiCG()
    solver = linear.IterativeSolver("toy", toy.build, toy.krylov)
    b = np.ones(n)
    K = sps.diags(np.full(n, 2.0), format="csr")
    solver.solve(K, b, 1e-8)                    # exact preconditioner: one iteration
    solver.solve(K, b, 1e-4)
    assert (solver.record.setups, solver.record.krylov) == (1, 2)
    # 40 distinct eigenvalues of the kept preconditioned operator: CG needs up to 40
    # iterations for 8 decades (5 per decade > 2 x 1), converges, and the next solve rebuilds
    K2 = sps.diags(np.repeat(np.linspace(1.0, 100.0, 40), 5), format="csr")
    x = solver.solve(K2, b, 1e-8)
    assert np.linalg.norm(K2 @ x - b) <= 1e-8 * np.linalg.norm(b)
    assert solver.record.setups == 1
    slow = solver.record.krylov - 2
    assert 20 < slow <= 40
    solver.solve(K2, b, 1e-8)
    assert (solver.record.setups, solver.record.krylov) == (2, 2 + slow + 1)
    assert solver.record.setup_time > 0.0


def test_a_failed_solve_rebuilds_at_once_and_a_failure_after_a_build_raises():
    n = 200
    toy = JacobiCG()
    solver = linear.IterativeSolver("toy", toy.build, toy.krylov)
    b = np.ones(n)
    K = sps.diags(np.linspace(1.0, 100.0, n), format="csr")
    solver.solve(K, b, 1e-2)
    assert solver.record.setups == 1
    with pytest.raises(SolverError, match=r"toy: no convergence to a relative residual of "
                                          r"1\.0e-08 in 1000 iterations"):
        solver.solve(K, np.full(n, np.nan), 1e-8)     # a right-hand side none reaches
    assert solver.record.setups == 2                # rebuilt once before giving up


def test_auto_picks_direct_up_to_the_crossover():
    assert linear.resolve("auto", linear.AUTO_UNKNOWNS, True) == "direct"
    assert linear.resolve("auto", linear.AUTO_UNKNOWNS + 1, True) == "amg"
    assert linear.resolve("auto", linear.AUTO_UNKNOWNS_SLOW + 1, False) == "amg"
    assert linear.resolve("direct", 10**7, False) == "direct"
    with pytest.raises(ValueError, match="linear solver must be one of"):
        linear.resolve("lu", 10, True)


def test_forcing_follows_eisenstat_walker_choice_2():
    assert forcing(1.0, None, None, 1e-10, 0.1) == 0.1           # the first direction
    assert forcing(1e-2, 1.0, 0.1, 1e-10, 0.1) == pytest.approx(0.9e-4)  # 0.9 (1e-2)^2
    # a previous forcing term of 0.5 keeps 0.9·0.25 = 0.225 > 0.1, capped at eta_max
    assert forcing(1e-2, 1.0, 0.5, 1e-10, 0.3) == pytest.approx(0.225)
    assert forcing(1e-2, 1.0, 0.5, 1e-10, 0.1) == 0.1
    # never below half the Newton tolerance over the residual
    assert forcing(1e-6, 1.0, 1e-3, 1e-8, 0.1) == pytest.approx(5e-3)
