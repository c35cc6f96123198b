"""Isotropic diffusion of the D > 0 species on linear tetrahedra (reference configuration).

Backward Euler with zero-flux boundaries and a lumped P1 mass:
    (M_L + dt D_i K) c_i^{n+1} = M_L c_i^*      for each diffusing species i.
K is upwinded (`netdsl.chemistry.positivity`), so the update keeps c >= 0 on every mesh, and conserves
1^T M_L c exactly (K has zero row sums). One sparse LU per (species, dt), the latest reused.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla
from skfem import Basis, BilinearForm, ElementTetP1, MeshTet, asm
from skfem.helpers import dot, grad

from netdsl.chemistry.positivity import upwinded_stiffness


KEEP = 6        # factorizations kept per species (TR-BDF2 with error control: 3 per step size)


@BilinearForm
def _laplace(u, v, _):
    return dot(grad(u), grad(v))


@BilinearForm
def _mass(u, v, _):
    return u * v


class Diffusion:
    """Diffusion operator for nd species at the mesh vertices; c arrays are [nv, nd]."""

    def __init__(self, points: np.ndarray, tets: np.ndarray, D: np.ndarray, *,
                 linear: str = "auto"):
        mesh = MeshTet(np.ascontiguousarray(np.asarray(points, float).T),
                        np.ascontiguousarray(np.asarray(tets).T))
        basis = Basis(mesh, ElementTetP1())
        K = asm(_laplace, basis).tocoo()
        self.K = sps.csc_matrix((upwinded_stiffness(K.row, K.col, K.data), (K.row, K.col)),
                                shape=K.shape)
        self.mass = np.asarray(asm(_mass, basis).sum(axis=1)).ravel()   # lumped, mm^3
        self.D = np.asarray(D, dtype=float)
        self._lu: OrderedDict[tuple[int, float], object] = OrderedDict()

    def _factor(self, i: int, dt: float):
        """The LU of M_L + dt D_i K; the last `KEEP` are kept (variable steps make new ones)."""
        key = (i, dt)
        if key in self._lu:
            self._lu.move_to_end(key)
        else:
            A = sps.diags(self.mass) + self.K * (dt * self.D[i])
            self._lu[key] = spla.splu(A.tocsc())
            while len(self._lu) > KEEP * len(self.D):
                self._lu.popitem(last=False)
        return self._lu[key]

    def step(self, c: np.ndarray, dt: float) -> np.ndarray:
        out = np.empty_like(c)
        for i in range(c.shape[1]):
            out[:, i] = self._factor(i, dt).solve(self.mass * c[:, i])
        return out

    def total(self, c: np.ndarray) -> np.ndarray:
        """Integral of each species over the reference domain, [nd]."""
        return self.mass @ c
