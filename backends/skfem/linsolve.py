"""Linear solvers for the Newton tangent: factor(A) once, solve(b) possibly many times, or an
iterative solve.

"pardiso"  MKL PARDISO through pypardiso (direct: LDLᵀ of the symmetric part, mtype −2),
           factored in single precision. "direct" where MKL loads.
"superlu"  scipy SuperLU (direct; "direct" without MKL, slow beyond ~30k dofs).
"amg"      pyamg smoothed aggregation (3x3 nodal blocks, rigid-body near-null space from the
           P2 node coordinates) preconditioning CG (symmetric tangent) or GMRES (a follower
           pressure makes the tangent nonsymmetric), under netdsl.mechanics.linear's policy.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from netdsl.errors import SolverError
from netdsl.mechanics import linear, pardiso
from netdsl.mechanics.pardiso import PardisoSolver


def available_solvers() -> list[str]:
    """Names of solvers `make_linear_solver` takes besides netdsl.mechanics.linear.CHOICES."""
    return ["pardiso", "superlu", "amg"] if pardiso.available() else ["superlu", "amg"]


def direct_name() -> str:
    """"pardiso" when MKL PARDISO loads (`netdsl.mechanics.pardiso.available`), else
    "superlu"."""
    return "pardiso" if pardiso.available() else "superlu"


def rigid_body_modes(coords: np.ndarray, free: np.ndarray) -> np.ndarray:
    """B[3N,6]: translations and infinitesimal rotations at node coordinates coords[N,3] (mm),
    zeroed on constrained dofs (free[3N] False)."""
    x = coords - coords.mean(axis=0)
    n = coords.shape[0]
    B = np.zeros((n, 3, 6))
    for i in range(3):
        B[:, i, i] = 1.0
    B[:, 0, 3], B[:, 1, 3] = -x[:, 1], x[:, 0]
    B[:, 1, 4], B[:, 2, 4] = -x[:, 2], x[:, 1]
    B[:, 0, 5], B[:, 2, 5] = x[:, 2], -x[:, 0]
    B = B.reshape(3 * n, 6)
    B[~free] = 0.0
    return B


class SuperLUSolver:
    """scipy SuperLU with a chosen column ordering (permc_spec)."""

    def __init__(self, permc_spec: str = "MMD_AT_PLUS_A"):
        self.permc_spec = permc_spec
        self._lu = None

    def factor(self, A: sps.csr_matrix) -> None:
        self._lu = spla.splu(A.tocsc(), permc_spec=self.permc_spec)

    def update(self, A: sps.csr_matrix) -> None:
        """Keep the old factorization (modified Newton)."""

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(b)


class PyamgKrylov:
    """Smoothed-aggregation AMG (pyamg; 3x3 nodal blocks, near-null space B [3N,6]) as the
    preconditioner of CG (`symmetric`) or GMRES: `build` and `krylov` of
    `netdsl.mechanics.linear.IterativeSolver`."""

    def __init__(self, near_null_space: np.ndarray, symmetric: bool):
        self.B, self.symmetric = near_null_space, symmetric
        self._M = None

    def build(self, A: sps.csr_matrix) -> None:
        import pyamg
        Ab = A.tobsr(blocksize=(3, 3))
        ml = pyamg.smoothed_aggregation_solver(
            Ab, B=self.B, symmetry="symmetric" if self.symmetric else "nonsymmetric",
            strength=("symmetric", {"theta": 0.0}), max_coarse=1000)
        self._M = ml.aspreconditioner(cycle="V")

    def krylov(self, A: sps.csr_matrix, b: np.ndarray, rtol: float, maxiter: int):
        count = [0]

        def cb(_):
            count[0] += 1

        if self.symmetric:
            x, info = spla.cg(A, b, rtol=rtol, atol=0.0, M=self._M, maxiter=maxiter,
                              callback=cb)
        else:
            x, info = spla.gmres(A, b, rtol=rtol, atol=0.0, M=self._M, maxiter=maxiter,
                                 restart=100, callback=cb, callback_type="pr_norm")
        return x, count[0], info == 0


def make_linear_solver(name: str, unknowns: int, near_null_space, symmetric: bool):
    """(solver, record) for `name`: a choice of netdsl.mechanics.linear.CHOICES (resolved for
    `unknowns`) or one of `available_solvers()`. A direct solver has factor/update/solve and
    record = its LinearRecord; "amg" gives a netdsl.mechanics.linear.IterativeSolver (record =
    its .record) on `near_null_space()` (a callable giving B [3N,6]); `symmetric`: CG, else
    GMRES (a direct solver factors the symmetric part for LDLᵀ either way)."""
    if name in linear.CHOICES:
        name = linear.resolve(name, unknowns, pardiso.available())
        name = direct_name() if name == "direct" else name
    if name == "pardiso":
        solver = PardisoSolver(True)
    elif name == "superlu":
        solver = SuperLUSolver()
    elif name == "amg":
        amg = PyamgKrylov(near_null_space(), symmetric)
        solver = linear.IterativeSolver("amg-cg" if symmetric else "amg-gmres", amg.build,
                                        amg.krylov)
        return solver, solver.record
    else:
        raise ValueError(f"unknown linear solver {name!r}; choose one of "
                         f"{list(linear.CHOICES) + available_solvers()}")
    return solver, linear.LinearRecord(name)
