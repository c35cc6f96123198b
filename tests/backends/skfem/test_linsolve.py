"""PARDISO wrapper: LDLᵀ of a matrix's symmetric part (gathered from the full CSR through a
cached map) and LU, against dense solves."""

import numpy as np
import pytest
import scipy.sparse as sps

pytest.importorskip("pypardiso")

from netdsl.backends.skfem.linsolve import PardisoSolver  # noqa: E402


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


@pytest.mark.parametrize("symmetric_matrix", [True, False])
def test_ldlt_factors_the_symmetric_part(symmetric_matrix):
    A = _matrix(60, 1, symmetric_matrix)
    b = np.arange(60, dtype=float)
    s = PardisoSolver(symmetric=True)
    s.factor(A)
    S = 0.5 * (A + A.T).toarray()
    assert np.allclose(s.solve(b), np.linalg.solve(S, b), rtol=1e-10, atol=1e-12)
    A2 = A.copy()
    A2.data *= 2.0                                     # same pattern: numeric phase only
    s.factor(A2)
    assert np.allclose(s.solve(b), np.linalg.solve(2 * S, b), rtol=1e-10, atol=1e-12)


def test_lu_solves_the_matrix_itself():
    A = _matrix(60, 2, False)
    b = np.linspace(-1, 1, 60)
    s = PardisoSolver(symmetric=False)
    s.factor(A)
    assert np.allclose(s.solve(b), np.linalg.solve(A.toarray(), b), rtol=1e-10, atol=1e-12)


def test_ldlt_rejects_a_nonsymmetric_pattern():
    A = sps.csr_matrix(np.array([[2.0, 1.0], [0.0, 3.0]]))
    with pytest.raises(ValueError, match="symmetric sparsity pattern"):
        PardisoSolver(symmetric=True).factor(A)
