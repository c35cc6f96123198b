"""Linear solvers for the Newton tangent: factor(A) once, solve(b) possibly many times, or an
iterative solve.

"pardiso"  MKL PARDISO through pypardiso (direct: LDLᵀ of the symmetric part, mtype −2),
           factored in single precision. "direct" where MKL loads.
"superlu"  scipy SuperLU (direct; "direct" without MKL, slow beyond ~30k dofs).
"amg"      one V-cycle of a pyamg smoothed-aggregation hierarchy (3x3 nodal blocks, rigid-body
           near-null space from the P2 node coordinates; Gauss–Seidel smoothing) preconditioning
           CG (symmetric tangent) or GMRES (where a follower pressure makes the tangent
           nonsymmetric), under netdsl.mechanics.linear's policy (docs/theory.md §7.4).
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
    """Smoothed-aggregation AMG (pyamg) as the preconditioner of CG or GMRES: `build` and
    `krylov` of `netdsl.mechanics.linear.IterativeSolver`. CG when the matrix is `symmetric`
    by construction or, checked at each build, to `SYMMETRY` relative (a follower pressure on
    a closed or supported surface), else GMRES; `record.name` (the solver's LinearRecord, when
    set) says which ("amg-cg", "amg-gmres").

    The hierarchy is built from the symmetric part of the matrix in 3x3 nodal blocks with the
    near-null space B [3N,6] (aggregation by `THETA`-strong couplings, Jacobi-smoothed
    prolongation); one V-cycle smooths with a forward Gauss–Seidel sweep before the coarse
    correction and a backward one after it (a symmetric preconditioner for CG), on the finest
    level with the matrix of the solve itself (the hierarchy may be older), and solves the
    coarsest level by LU. OpenBLAS runs single-threaded inside: its threads' hand-over costs
    ~10 ms per vector dot on a busy 2-core machine (a thousand times the dot itself).
    """

    THETA = 0.0          # strength of connection for the aggregation
    MAX_COARSE = 1000    # unknowns of the coarsest level at most
    SYMMETRY = 1e-12     # max |A - Aᵀ| / max |A| below which CG is used

    def __init__(self, near_null_space: np.ndarray, symmetric: bool):
        self.B, self.symmetric, self.record = near_null_space, symmetric, None
        self._cg = symmetric
        self._levels, self._coarse = [], None

    def build(self, A: sps.csr_matrix) -> None:
        import pyamg
        H = A
        if not self.symmetric:
            skew = abs(A - A.T).max()
            self._cg = skew <= self.SYMMETRY * abs(A).max()
            H = A if self._cg else ((A + A.T) * 0.5).tocsr()
        if self.record is not None:
            self.record.name = "amg-cg" if self._cg else "amg-gmres"
        linear.single_threaded_blas()
        ml = pyamg.smoothed_aggregation_solver(
            H.tobsr(blocksize=(3, 3)), B=self.B, symmetry="symmetric",
            strength=("symmetric", {"theta": self.THETA}), max_coarse=self.MAX_COARSE,
            improve_candidates=None, presmoother=None, postsmoother=None)
        self._levels = [(lv.A.tocsr() if k else None, lv.P, lv.R)
                        for k, lv in enumerate(ml.levels[:-1])]
        self._coarse = spla.splu(ml.levels[-1].A.tocsc())

    def _cycle(self, k: int, A, b: np.ndarray) -> np.ndarray:
        """One V-cycle from level k (A its matrix) on b."""
        from pyamg.relaxation.relaxation import gauss_seidel
        if k == len(self._levels):
            return self._coarse.solve(b)
        _, P, R = self._levels[k]
        x = np.zeros_like(b)
        gauss_seidel(A, x, b, sweep="forward")
        coarse = self._levels[k + 1][0] if k + 1 < len(self._levels) else None
        x += P @ self._cycle(k + 1, coarse, R @ (b - A @ x))
        gauss_seidel(A, x, b, sweep="backward")
        return x

    def krylov(self, A: sps.csr_matrix, b: np.ndarray, rtol: float, maxiter: int):
        count = [0]

        def cb(_):
            count[0] += 1

        M = spla.LinearOperator(A.shape, lambda r: self._cycle(0, A, np.ravel(r)), dtype=float)
        linear.single_threaded_blas()
        if self._cg:
            x, info = spla.cg(A, b, rtol=rtol, atol=0.0, M=M, maxiter=maxiter,
                              callback=cb)
        else:
            x, info = spla.gmres(A, b, rtol=rtol, atol=0.0, M=M, maxiter=maxiter,
                                 restart=100, callback=cb, callback_type="pr_norm")
        return x, count[0], info == 0


def make_linear_solver(name: str, unknowns: int, near_null_space, symmetric: bool):
    """(solver, record) for `name`: a choice of netdsl.mechanics.linear.CHOICES (resolved for
    `unknowns`) or one of `available_solvers()`. A direct solver has factor/update/solve and
    record = its LinearRecord; "amg" gives a netdsl.mechanics.linear.IterativeSolver (record =
    its .record) on `near_null_space()` (a callable giving B [3N,6]); `symmetric`: CG, else
    CG or GMRES as each build finds the matrix (a direct solver factors the symmetric part for
    LDLᵀ either way)."""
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
        amg.record = solver.record
        return solver, solver.record
    else:
        raise ValueError(f"unknown linear solver {name!r}; choose one of "
                         f"{list(linear.CHOICES) + available_solvers()}")
    return solver, linear.LinearRecord(name)
