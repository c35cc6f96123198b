"""Linear solvers for the Newton tangent: factor(A) once, solve(b) possibly many times.

"pardiso"  MKL PARDISO through pypardiso (direct: LDLᵀ of the symmetric part, mtype −2, or
           nonsymmetric LU, mtype 11), factored in single precision. Default.
"superlu"  scipy SuperLU (direct; fallback without MKL, slow beyond ~30k dofs).
"amg-cg" / "amg-gmres"  pyamg smoothed aggregation (3x3 nodal blocks, rigid-body near-null
           space from the P2 node coordinates) preconditioning CG (symmetric tangent) or GMRES
           (follower pressure makes the tangent nonsymmetric).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from netdsl.errors import SolverError
from netdsl.mechanics import pardiso
from netdsl.mechanics.pardiso import PardisoSolver


def available_solvers() -> list[str]:
    """Names accepted by `make_linear_solver` that can run in this environment."""
    names = ["pardiso", "superlu"] if pardiso.available() else ["superlu"]
    try:
        import pyamg  # noqa: F401
        names += ["amg-cg", "amg-gmres"]
    except ImportError:
        pass
    return names


def default_solver_name() -> str:
    """"pardiso" when MKL PARDISO loads (`netdsl.mechanics.pardiso.available`), else
    "superlu"."""
    return available_solvers()[0]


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

    needs_current_matrix = False

    def __init__(self, permc_spec: str = "MMD_AT_PLUS_A"):
        self.permc_spec = permc_spec
        self._lu = None

    def factor(self, A: sps.csr_matrix) -> None:
        self._lu = spla.splu(A.tocsc(), permc_spec=self.permc_spec)

    def update(self, A: sps.csr_matrix) -> None:
        """Keep the old factorization (modified Newton)."""

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(b)


class AmgKrylovSolver:
    """Smoothed-aggregation AMG preconditioned CG or GMRES; `rtol` is relative to ‖b‖."""

    needs_current_matrix = True

    def __init__(self, near_null_space: np.ndarray, method: str = "cg", rtol: float = 1e-10,
                 maxiter: int = 500):
        self.B, self.method, self.rtol, self.maxiter = near_null_space, method, rtol, maxiter
        self._A = self._M = None
        self.iterations = 0

    def factor(self, A: sps.csr_matrix) -> None:
        import pyamg
        Ab = A.tobsr(blocksize=(3, 3))
        sym = "symmetric" if self.method == "cg" else "nonsymmetric"
        ml = pyamg.smoothed_aggregation_solver(Ab, B=self.B, symmetry=sym,
                                               strength=("symmetric", {"theta": 0.0}),
                                               max_coarse=1000)
        self._A, self._M = A, ml.aspreconditioner(cycle="V")

    def update(self, A: sps.csr_matrix) -> None:
        """Iterate on the new matrix, keep the old hierarchy as preconditioner."""
        self._A = A

    def solve(self, b: np.ndarray) -> np.ndarray:
        count = [0]

        def cb(_):
            count[0] += 1

        krylov = spla.cg if self.method == "cg" else spla.gmres
        kw = dict(restart=100) if self.method == "gmres" else {}
        x, info = krylov(self._A, b, rtol=self.rtol, atol=0.0, M=self._M, maxiter=self.maxiter,
                         callback=cb, **kw)
        self.iterations = count[0]
        if info != 0:
            raise SolverError(f"AMG-{self.method} did not reach rtol={self.rtol:g} in "
                              f"{self.maxiter} iterations")
        return x


def make_linear_solver(name: str, near_null_space: np.ndarray | None = None,
                       symmetric: bool = False, **options):
    """A solver object with factor(A)/solve(b) for `name` in `available_solvers()`; `symmetric`
    says the matrices to factor are symmetric (PARDISO then uses LDLᵀ)."""
    if name == "pardiso":
        return PardisoSolver(symmetric)
    if name == "superlu":
        return SuperLUSolver(**options)
    if name in ("amg-cg", "amg-gmres"):
        return AmgKrylovSolver(near_null_space, method=name[4:], **options)
    raise ValueError(f"unknown linear solver {name!r}; available: {available_solvers()}")
