"""PARDISO wrapper: LDLᵀ of a matrix's symmetric part (gathered from the full CSR through a
cached map) and LU, in single (the default) and double precision, against dense solves."""

import numpy as np
import pytest
import scipy.sparse as sps

pytest.importorskip("pypardiso")

from netdsl.mechanics.pardiso import PardisoSolver  # noqa: E402


def _matrix(n, seed, symmetric):
    rng = np.random.default_rng(seed)
    M = sps.random(n, n, density=0.05, random_state=rng, format="csr")
    pattern = (M + M.T + sps.eye(n)).tocsr()
    pattern.data[:] = rng.standard_normal(pattern.nnz)
    A = pattern + 4 * n ** 0.5 * sps.eye(n)           # indefinite spectrum shifted, regular
    A = A.tocsr()
    A.sort_indices()
    if symmetric:
        A = ((A + A.T) * 0.5).tocsr()
        A.sort_indices()
    return A


def _close(x, exact, single):
    """Relative error in the 2-norm within the precision's rounding (the test matrices are
    well conditioned)."""
    tol = 1e-5 if single else 1e-11
    assert x.dtype == np.float64
    assert np.linalg.norm(x - exact) <= tol * np.linalg.norm(exact)


@pytest.mark.parametrize("single", [True, False])
@pytest.mark.parametrize("symmetric_matrix", [True, False])
def test_ldlt_factors_the_symmetric_part(symmetric_matrix, single):
    A = _matrix(60, 1, symmetric_matrix)
    b = np.arange(60, dtype=float)
    s = PardisoSolver(symmetric=True, single=single)
    s.factor(A)
    S = 0.5 * (A + A.T).toarray()
    _close(s.solve(b), np.linalg.solve(S, b), single)
    A2 = A.copy()
    A2.data *= 2.0                                     # same pattern: numeric phase only
    s.factor(A2)
    _close(s.solve(b), np.linalg.solve(2 * S, b), single)


@pytest.mark.parametrize("single", [True, False])
def test_lu_solves_the_matrix_itself(single):
    A = _matrix(60, 2, False)
    b = np.linspace(-1, 1, 60)
    s = PardisoSolver(symmetric=False, single=single)
    s.factor(A)
    _close(s.solve(b), np.linalg.solve(A.toarray(), b), single)


def test_single_precision_is_not_double():
    """The default really factors in single precision: its error is far above double's."""
    A = _matrix(60, 3, True)
    b = np.ones(60)
    exact = np.linalg.solve(A.toarray(), b)
    errors = []
    for single in (True, False):
        s = PardisoSolver(symmetric=True, single=single)
        s.factor(A)
        errors.append(np.linalg.norm(s.solve(b) - exact) / np.linalg.norm(exact))
    assert errors[0] > 1e-9 > 1e3 * errors[1]


def test_the_upper_triangle_maps_match_scipy():
    """`_symmetric_upper` (one numba pass) against scipy: the upper triangle's positions, the
    positions of their transposes, and its 1-based ia/ja; a pattern whose transpose differs in
    one entry only is refused."""
    from netdsl.mechanics.pardiso import _symmetric_upper

    A = _matrix(80, 5, False)
    upper, transpose, ia, ja, ok = _symmetric_upper(A.indptr, A.indices)
    assert ok
    rows = np.repeat(np.arange(80), np.diff(A.indptr))
    np.testing.assert_array_equal(upper, np.flatnonzero(A.indices >= rows))
    numbers = sps.csr_matrix((np.arange(A.nnz), A.indices, A.indptr), shape=A.shape)
    np.testing.assert_array_equal(transpose, numbers.T.tocsr().data[upper])
    U = sps.triu(A).tocsr()
    U.sort_indices()
    np.testing.assert_array_equal(ia, U.indptr + 1)
    np.testing.assert_array_equal(ja, U.indices + 1)
    B = A.tolil()
    i, j = next((i, j) for i, j in zip(*A.nonzero()) if i != j)
    B[i, j] = 0.0
    B = B.tocsr()
    B.eliminate_zeros()
    B.sort_indices()
    assert not _symmetric_upper(B.indptr, B.indices)[4]


def test_ldlt_rejects_a_nonsymmetric_pattern():
    A = sps.csr_matrix(np.array([[2.0, 1.0], [0.0, 3.0]]))
    with pytest.raises(ValueError, match="symmetric sparsity pattern"):
        PardisoSolver(symmetric=True).factor(A)


def test_mkl_runtime_is_named_for_pypardiso(monkeypatch):
    """The solver names MKL's runtime (PYPARDISO_MKL_RT) from the installed mkl distribution,
    so pypardiso skips its search of the environment's whole lib tree; a user's setting wins."""
    import os

    from netdsl.mechanics import pardiso

    monkeypatch.delenv("PYPARDISO_MKL_RT", raising=False)
    pardiso._name_mkl_runtime.cache_clear()
    pardiso.PardisoSolver(symmetric=True)
    path = os.environ["PYPARDISO_MKL_RT"]
    assert os.path.isfile(path) and "mkl_rt" in os.path.basename(path)
    monkeypatch.setenv("PYPARDISO_MKL_RT", "/chosen/by/the/user")
    pardiso._name_mkl_runtime.cache_clear()
    pardiso._name_mkl_runtime()
    assert os.environ["PYPARDISO_MKL_RT"] == "/chosen/by/the/user"
    pardiso._name_mkl_runtime.cache_clear()


def test_an_unloadable_mkl_runtime_is_one_located_line(tmp_path):
    """A PYPARDISO_MKL_RT naming no library: exit 2 and one line naming the variable (in a
    fresh process: this one has loaded pypardiso already), not a silent fallback to SuperLU."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYPARDISO_MKL_RT=str(tmp_path / "libmkl_rt.so"))
    proc = subprocess.run([sys.executable, "-m", "netdsl", "simulate", "models/graft_case1.toml",
                           "--resolution", "coarse", "--out", str(tmp_path / "run")],
                          env=env, capture_output=True, text=True)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f"PYPARDISO_MKL_RT={tmp_path / 'libmkl_rt.so'}: cannot load MKL")
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("size", [1e60, 1e-60])
def test_a_single_precision_solve_scales_a_right_hand_side_out_of_its_range(size):
    """float32 holds 1e±38: a right-hand side of 1e±60 is solved scaled by a power of two."""
    A = sps.csr_matrix(np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]]))
    solver = PardisoSolver(symmetric=True, single=True)
    solver.factor(A)
    b = np.array([1.0, -2.0, 0.5])
    x = solver.solve(size * b)
    assert np.all(np.isfinite(x)) and np.abs(x).max() > 0
    np.testing.assert_allclose(x / size, np.linalg.solve(A.toarray(), b), rtol=1e-6)
