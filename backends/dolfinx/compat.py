"""Every DOLFINx version difference used by this backend, in one place.

Tested on DOLFINx 0.5.2 (Debian 12). The branches for 0.7-0.10 follow those releases' documented
APIs and are not exercised by this project's tests. Newton is netdsl's own
(`netdsl.mechanics.newton`), so only form assembly and PETSc vectors are needed from DOLFINx.
"""

from __future__ import annotations

import inspect

import dolfinx
import dolfinx.fem.petsc  # noqa: F401  (not imported by `import dolfinx` in 0.5)
import numpy as np
import ufl
from petsc4py import PETSc

VERSION = tuple(int(p) for p in dolfinx.__version__.split(".")[:2])


def create_tet_mesh(comm, points: np.ndarray, tets: np.ndarray):
    """Distributed linear tetrahedral mesh from the full arrays held by rank 0 (mm)."""
    if comm.rank != 0:
        points, tets = np.zeros((0, 3)), np.zeros((0, 4), np.int64)
    if VERSION < (0, 7):
        element = ufl.VectorElement("Lagrange", ufl.tetrahedron, 1)
    else:
        import basix.ufl
        element = basix.ufl.element("Lagrange", "tetrahedron", 1, shape=(3,))
    params = inspect.signature(dolfinx.mesh.create_mesh).parameters
    key = "domain" if "domain" in params else "e"
    return dolfinx.mesh.create_mesh(comm, cells=np.asarray(tets, np.int64),
                                    x=np.asarray(points, np.float64), **{key: ufl.Mesh(element)})


def function_space(mesh, degree: int, shape: tuple[int, ...] = (), discontinuous=False):
    """Lagrange space of `degree` with value shape () or (n,); `discontinuous`: the DG one."""
    family = "DG" if discontinuous else "Lagrange"
    if VERSION < (0, 7):
        if shape:
            return dolfinx.fem.VectorFunctionSpace(mesh, (family, degree), dim=shape[0])
        return dolfinx.fem.FunctionSpace(mesh, (family, degree))
    return dolfinx.fem.functionspace(mesh, (family, degree, shape))


def cell_table(adjacency, width: int) -> np.ndarray:
    """An AdjacencyList (0.5) or 2-D array (>= 0.7) of fixed `width` as an int array [n, width]."""
    array = getattr(adjacency, "array", adjacency)
    return np.asarray(array).reshape(-1, width)


def geometry_dofmap(mesh) -> np.ndarray:
    """Geometry node ids of each local cell [ncells, 4]."""
    return cell_table(mesh.geometry.dofmap, 4)


def petsc_vector(function):
    """The PETSc Vec sharing memory with a Function's local (owned + ghost) values."""
    vec = getattr(function.x, "petsc_vec", None)        # >= 0.8
    return vec if vec is not None else function.vector

def configure_direct(ksp, prefix: str, symmetric: bool, krylov: int = 0,
                     rtol: float = 1e-6) -> None:
    """Make a KSP a MUMPS factorization, Cholesky (LDLᵀ) for symmetric matrices else LU, set
    through the PETSc options under the KSP's own `prefix`: applied alone (`krylov` = 0) or as
    the right preconditioner of GMRES with at most `krylov` iterations to relative residual
    `rtol` (a kept factorization of an earlier operator then still gives the current solve).
    The options are removed from PETSc's database once the KSP has read them: the database holds
    512 entries, and a run with variable steps makes a diffusion solver per step size (it
    overflowed after about 60 of them)."""
    values = ({"ksp_type": "gmres", "ksp_pc_side": "right", "ksp_gmres_restart": krylov,
               "ksp_max_it": krylov, "ksp_rtol": rtol, "ksp_atol": 0.0} if krylov
              else {"ksp_type": "preonly"})
    values.update(pc_type="cholesky" if symmetric else "lu",
                  pc_factor_mat_solver_type="mumps")
    set_options(ksp, prefix, values)


def set_options(ksp, prefix: str, values: dict) -> None:
    """Configure a KSP from PETSc options {name: value} under its own `prefix`, then remove
    them from PETSc's database (`configure_direct`)."""
    ksp.setOptionsPrefix(prefix)
    opts = PETSc.Options()
    for name, value in values.items():
        opts[prefix + name] = value
    ksp.setFromOptions()
    for name in values:
        opts.delValue(prefix + name)
