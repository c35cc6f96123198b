"""Isotropic diffusion of the D > 0 species on linear tetrahedra (reference configuration).

Backward Euler with zero-flux boundaries and a lumped P1 mass:
    (M_L + dt D_i K) c_i^{n+1} = M_L c_i^*      for each diffusing species i.
K is upwinded (`netdsl.chemistry.positivity`), so the update keeps c >= 0 on every mesh, and conserves
1^T M_L c exactly (K has zero row sums). `linear` (`netdsl.mechanics.linear`): "direct" keeps one
sparse LU per (species, dt), the latest reused; "amg" one smoothed-aggregation hierarchy (pyamg)
per (species, dt) preconditioning CG from the previous c to a relative residual of `RTOL`, then
a uniform shift restores 1^T M_L c to rounding (positivity holds to the tolerance); "auto" picks
by the vertex count (`netdsl.mechanics.linear.resolve` with SuperLU as the direct solver: one
factorization took 2.0 s at 28k vertices and 42 s at 109k, a hierarchy 0.07 s and 0.2 s).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla
from skfem import Basis, BilinearForm, ElementTetP1, MeshTet, asm
from skfem.helpers import dot, grad

from netdsl.chemistry.positivity import upwinded_stiffness
from netdsl.errors import SolverError
from netdsl.mechanics import linear as linear_choice

KEEP = 6        # solvers kept per species (TR-BDF2 with error control: 3 per step size)
RTOL = 1e-10    # relative residual of an "amg" solve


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
        self.linear = linear_choice.resolve(linear, len(self.mass), False)
        self._solvers: OrderedDict[tuple[int, float], object] = OrderedDict()

    def _solver(self, i: int, dt: float):
        """The LU (or pyamg hierarchy) of M_L + dt D_i K; the last `KEEP` per species are kept
        (variable steps make new ones)."""
        key = (i, dt)
        if key in self._solvers:
            self._solvers.move_to_end(key)
        else:
            A = sps.diags(self.mass) + self.K * (dt * self.D[i])
            self._solvers[key] = spla.splu(A.tocsc()) if self.linear == "direct" else _amg(A)
            while len(self._solvers) > KEEP * len(self.D):
                self._solvers.popitem(last=False)
        return self._solvers[key]

    def step(self, c: np.ndarray, dt: float) -> np.ndarray:
        out = np.empty_like(c)
        for i in range(c.shape[1]):
            solver, b = self._solver(i, dt), self.mass * c[:, i]
            if self.linear == "direct":
                out[:, i] = solver.solve(b)
                continue
            linear_choice.single_threaded_blas()
            x, info = solver.solve(b, x0=c[:, i], tol=RTOL, accel="cg",
                                   maxiter=linear_choice.MAX_ITERATIONS, return_info=True)
            if info != 0:
                raise SolverError(f"diffusion: the amg solve did not reach a relative residual "
                                  f"of {RTOL:g} in {linear_choice.MAX_ITERATIONS} iterations")
            out[:, i] = x + (b.sum() - self.mass @ x) / self.mass.sum()
        return out

    def total(self, c: np.ndarray) -> np.ndarray:
        """Integral of each species over the reference domain, [nd]."""
        return self.mass @ c


def _amg(A: sps.spmatrix):
    """pyamg's smoothed-aggregation hierarchy of the SPD matrix A."""
    import pyamg
    linear_choice.single_threaded_blas()
    return pyamg.smoothed_aggregation_solver(A.tocsr(), symmetry="symmetric")
