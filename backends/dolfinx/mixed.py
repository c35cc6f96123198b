"""The mixed (mean-dilatation, P2–P0) formulation on DOLFINx, condensed onto the displacement:
the volumetric energy U is evaluated at each element's mean elastic dilatation
Θ_e = ∫_e J dX / V_e, V_e = ∫_e Jg dX (docs/theory.md), so the unknowns stay the P2
displacement and the Newton core is unchanged.

Per cell, Θ_e and V_e come from two assembled DG0 vectors, p_e = U'(Θ_e) and U''(Θ_e) from
`material.volumetric_derivatives`. The residual gains Σ_e p_e ∫_e J F⁻ᵀ : ∇δu with p a DG0
Function that `ufl.derivative` holds fixed (the tangent gets p ∂²J); the rank-one terms
Σ_e (U''(Θ_e)/V_e) b_e b_eᵀ, b_e = ∫_e J F⁻ᵀ : ∇N, are Bᵀ D B with B the assembled DG0 × P2
matrix of ∫ q J F⁻ᵀ : ∇du and D = diag(U''/V_e), added to the assembled tangent. B is
assembled with the Dirichlet columns zeroed, so the product has zero Dirichlet rows and
columns and the tangent keeps its unit diagonal there. Collective under MPI.
"""

from __future__ import annotations

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from netdsl.mechanics import material

from . import compat


class MeanDilatation:
    """The element pressures p_e (a DG0 Function, MPa) of a displacement u and the condensed
    volumetric tangent. `k` is the UFL kinematics of u of the law's `energy_part`, `dx` the
    mechanics measure, `bcs` the displacement's Dirichlet conditions (P2 and a law that takes
    the mixed formulation: checked by `netdsl.mechanics.solver.setup`)."""

    def __init__(self, mesh, k: dict, law, dx, V, bcs):
        self.law, self.bcs, self.comm = law, bcs, mesh.comm
        Q = compat.function_space(mesh, 0, discontinuous=True)
        self.p = dolfinx.fem.Function(Q)
        self._n = Q.dofmap.index_map.size_local
        q = ufl.TestFunction(Q)
        self._cell_J = dolfinx.fem.form(k["J"] * q * dx)
        self._cell_Jg = dolfinx.fem.form(k["Jg"] * q * dx)
        self._dJ = k["J"] * ufl.inv(k["F"]).T                 # ∂J/∂F
        self._B_form = dolfinx.fem.form(
            ufl.inner(self._dJ, ufl.grad(ufl.TrialFunction(V))) * q * dx)
        self._B = dolfinx.fem.petsc.create_matrix(self._B_form)
        self._d = self._B.createVecLeft()
        self._DB = self._product = None
        self.theta = self.volume = np.ones(self._n)

    def residual_term(self, v):
        """The UFL integrand p J F⁻ᵀ : ∇v of the residual (v the test function)."""
        return self.p * ufl.inner(self._dJ, ufl.grad(v))

    def update(self) -> bool:
        """V_e, Θ_e and p_e = U'(Θ_e) of this rank's cells at the loaded u and θ; whether
        every Θ_e of every rank is positive (a state with Θ_e ≤ 0 is inadmissible; its p_e
        is that of Θ_e = 1)."""
        J, Vg = (assemble_owned(form) for form in (self._cell_J, self._cell_Jg))
        self.volume, self.theta = Vg, J / Vg
        positive = self.theta > 0
        admissible = self.comm.allreduce(bool(positive.all()), op=MPI.LAND)
        _, dU, d2U = material.volumetric_derivatives(self.law,
                                                     np.where(positive, self.theta, 1.0))
        self.p.x.array[:self._n] = dU
        self.p.x.scatter_forward()
        self._d.array[:] = d2U / Vg
        return admissible

    def add_tangent(self, A) -> None:
        """A += Bᵀ D B at the state of the last `update` (A assembled, same layout)."""
        B = self._B
        B.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(B, self._B_form, bcs=self.bcs)
        B.assemble()
        self._DB = B.copy(self._DB, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self._DB.diagonalScale(L=self._d)
        self._product = B.transposeMatMult(self._DB, result=self._product)
        A.axpy(1.0, self._product, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)


def assemble_owned(form) -> np.ndarray:
    """This rank's owned entries of an assembled DG0 vector."""
    b = dolfinx.fem.petsc.assemble_vector(form)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    values = b.array.copy()
    b.destroy()
    return values
