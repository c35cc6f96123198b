"""Isotropic diffusion of nd species on P1 tetrahedra (reference configuration) with DOLFINx.

Backward Euler with zero-flux boundaries and a lumped P1 mass M_L:
    (M_L + dt D_i K) c_i^{n+1} = M_L c_i^n      for each species i with D_i > 0,
species with D_i = 0 are left unchanged. K is upwinded (`netdsl.chemistry.positivity`), so c stays >= 0
on every mesh; 1ᵀ M_L c is conserved (K has zero row sums).
One solver per (D_i, dt), the latest reused: a MUMPS Cholesky factorization (`linear`
"direct"), or CG preconditioned by PETSc GAMG ("amg") to a relative residual of `RTOL` from
the old concentrations; "auto" chooses by the vertex count (`netdsl.mechanics.linear.resolve`).
Units: mm, year, mm²/year.
"""

from __future__ import annotations

import itertools
from collections import OrderedDict

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from netdsl.chemistry.positivity import upwinded_stiffness
from netdsl.errors import SolverError
from netdsl.mechanics import linear as linear_solvers

from . import compat
from .krylov import gamg_ksp
from .vertices import VertexMap

_instances = itertools.count()
KEEP = 6        # factorizations kept per diffusivity (TR-BDF2 with error control: 3 per step size)
RTOL = 1e-12    # relative residual of an "amg" solve


class Diffusion:
    """Diffusion operator on points[nv,3] (mm), tets[ne,4] for D[nd] (mm²/year).

    Concentrations are [nv, nd] arrays in input vertex order, complete on every rank; under
    MPI `step` is collective. `linear`: one of netdsl.mechanics.linear.CHOICES.
    """

    def __init__(self, points, tets, D, *, comm=MPI.COMM_WORLD, linear="auto"):
        self.D = np.atleast_1d(np.asarray(D, np.float64))
        self.comm, self.nv = comm, len(points)
        self.linear = linear_solvers.resolve(linear, self.nv, True)
        mesh = compat.create_tet_mesh(comm, np.asarray(points, np.float64), tets)
        self.vmap = VertexMap(mesh, self.nv)
        self.V = V = compat.function_space(mesh, 1)
        c, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 2})
        self.K = dolfinx.fem.petsc.assemble_matrix(
            dolfinx.fem.form(ufl.inner(ufl.grad(c), ufl.grad(v)) * dx))
        self.K.assemble()
        _upwind(self.K)
        ml = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(v * dx))
        ml.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self.n_owned = V.dofmap.index_map.size_local
        self._ids = self.vmap.p1_input_ids(V)[:self.n_owned]
        self.mass_owned = ml.array.copy()
        self.mass = self.vmap.to_input(V, self.mass_owned)       # [nv], mm³
        self._rhs, self._sol = self.K.createVecs()
        self._ksp: OrderedDict[tuple[float, float], PETSc.KSP] = OrderedDict()

    def _solver(self, D: float, dt: float) -> PETSc.KSP:
        """The solver of M_L + dt D K (factored, or CG + GAMG set up); the last `KEEP` per
        diffusivity are kept (collective)."""
        key = (D, dt)
        if key in self._ksp:
            self._ksp.move_to_end(key)
        else:
            A = self.K.copy()
            A.scale(dt * D)
            diag = A.createVecLeft()
            diag.array[:] = self.mass_owned
            A.setDiagonal(diag, addv=PETSc.InsertMode.ADD_VALUES)
            if self.linear == "amg":
                ksp = gamg_ksp(A, symmetric=True)
                ksp.setTolerances(rtol=RTOL, atol=0.0, max_it=linear_solvers.MAX_ITERATIONS)
                ksp.setInitialGuessNonzero(True)
            else:
                ksp = PETSc.KSP().create(self.comm)
                ksp.setOperators(A)
                compat.configure_direct(ksp, f"netdsl_diffusion_{next(_instances)}_",
                                        symmetric=True)
            self._ksp[key] = ksp
            while len(self._ksp) > KEEP * len(set(self.D.tolist())):
                self._ksp.popitem(last=False)[1].destroy()
        return self._ksp[key]

    def step(self, c: np.ndarray, dt: float) -> np.ndarray:
        """One backward-Euler step of length dt (year) of c[nv, nd]; returns c_new[nv, nd]."""
        c = np.asarray(c, np.float64)
        out = c.copy()
        for i, D in enumerate(self.D):
            if D == 0.0:
                continue
            self._rhs.array[:] = self.mass_owned * c[self._ids, i]
            self._sol.array[:] = c[self._ids, i]
            ksp = self._solver(float(D), float(dt))
            ksp.solve(self._rhs, self._sol)
            if ksp.getConvergedReason() < 0:
                raise SolverError(f"diffusion: the {self.linear} solve failed (KSP reason "
                                  f"{ksp.getConvergedReason()})")
            out[:, i] = self.vmap.to_input(self.V, self._sol.array)
        return out

    def total(self, c: np.ndarray) -> np.ndarray:
        """1ᵀ M_L c: integral of each species over the reference domain, [nd]."""
        return self.mass @ np.asarray(c, np.float64)


def _upwind(K: PETSc.Mat) -> None:
    """Replace this rank's rows of the assembled K by `upwinded_stiffness` (same pattern)."""
    start, end = K.getOwnershipRange()
    indptr, cols, vals = K.getValuesCSR()
    rows = np.repeat(np.arange(start, end), np.diff(indptr))
    new = upwinded_stiffness(rows - start, cols - start, vals)
    for i in np.flatnonzero(np.diff(indptr)):
        a, b = indptr[i], indptr[i + 1]
        K.setValues(start + i, cols[a:b], new[a:b], addv=PETSc.InsertMode.INSERT_VALUES)
    K.assemble()
