"""netdsl.chemistry.positivity: the upwinded stiffness is an M-matrix with K's row sums and symmetry."""

import numpy as np
import scipy.sparse as sps
from skfem import Basis, ElementTetP1, MeshTet, asm
from skfem.models.poisson import laplace

from netdsl.meshes import builtin_mesh
from netdsl.chemistry.positivity import upwinded_stiffness


def stiffness(mesh):
    m = MeshTet(np.ascontiguousarray(mesh.points.T), np.ascontiguousarray(mesh.tets.T))
    return asm(laplace, Basis(m, ElementTetP1())).tocoo()


def upwinded(K):
    return sps.coo_matrix((upwinded_stiffness(K.row, K.col, K.data), (K.row, K.col)),
                          shape=K.shape).tocsr()


def test_obtuse_tube_couplings_are_removed_keeping_row_sums_and_symmetry():
    K = stiffness(builtin_mesh("tube", 1))
    off = K.row != K.col
    assert (K.data[off] > 1e-12 * np.abs(K.data).max()).any()     # the mesh has obtuse tets
    L = upwinded(K)
    offdiag = L - sps.diags(L.diagonal())
    assert offdiag.max() <= 0.0
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0,
                               atol=1e-12 * np.abs(K.data).max())
    assert abs(L - L.T).max() <= 1e-14 * np.abs(K.data).max()
    assert L.diagonal().min() > 0


def test_an_m_matrix_is_left_unchanged():
    K = sps.coo_matrix(np.array([[2.0, -1.0, -1.0], [-1.0, 1.0, 0.0], [-1.0, 0.0, 1.0]]))
    np.testing.assert_array_equal(upwinded_stiffness(K.row, K.col, K.data), K.data)
