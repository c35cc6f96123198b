"""netdsl.mechanics.krylov: FGMRES with an exact, a stale and no preconditioner."""

import numpy as np

from netdsl.mechanics.krylov import fgmres


def _system(n=60, seed=1):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) + 12 * np.eye(n)
    return A, rng.normal(size=n), rng


def test_an_exact_preconditioner_solves_in_one_iteration():
    A, b, _ = _system()
    Ainv = np.linalg.inv(A)
    x, k, ok = fgmres(lambda v: A @ v, lambda v: Ainv @ v, b, 1e-12, 5)
    assert ok and k == 1
    assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b)


def test_a_stale_preconditioner_needs_a_few_iterations_and_meets_rtol():
    A, b, rng = _system()
    Ainv = np.linalg.inv(A)
    A2 = A + 0.3 * rng.normal(size=A.shape)           # the tangent after the state moved
    x, k, ok = fgmres(lambda v: A2 @ v, lambda v: Ainv @ v, b, 1e-10, 40)
    assert ok and 1 < k < 40
    assert np.linalg.norm(A2 @ x - b) <= 1e-10 * np.linalg.norm(b) * 1.01


def test_no_preconditioner_reaches_the_exact_solution_at_full_dimension_and_reports_failure():
    A, b, _ = _system(n=20)
    x, k, ok = fgmres(lambda v: A @ v, lambda v: v, b, 1e-11, 20)
    assert ok and np.allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)
    x, k, ok = fgmres(lambda v: A @ v, lambda v: v, b, 1e-11, 2)
    assert not ok and k == 2
    r = np.linalg.norm(A @ x - b)
    assert r < np.linalg.norm(b)                       # still the best in its 2-D space


def test_a_zero_right_hand_side_gives_zero():
    A, b, _ = _system(n=5)
    x, k, ok = fgmres(lambda v: A @ v, lambda v: v, np.zeros(5), 1e-10, 5)
    assert ok and k == 0 and not x.any()
