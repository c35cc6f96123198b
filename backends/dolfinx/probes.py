"""Point evaluation on the DOLFINx backend: the displacement, its gradient and θ at reference
points, by a UFL expression at the points' coordinates in the reference cell of the cell
containing each (found with DOLFINx's bounding-box tree). Under MPI the expression is compiled
on every rank (collectively, for the same points), the rank owning the cell of a point
evaluates it and the values are summed over the ranks."""

from __future__ import annotations

import weakref

import dolfinx
import dolfinx.geometry
import numpy as np
import ufl
from mpi4py import MPI

from . import compat

_PREPARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""discretization -> (points, owned cells, owner ranks, compiled expression) of its probes"""


def _owned_cells(mesh, X: np.ndarray) -> np.ndarray:
    """The owned local cell containing each point X [np, 3] (mm), -1 where none here."""
    if hasattr(dolfinx.geometry, "bb_tree"):                     # DOLFINx >= 0.7
        tree = dolfinx.geometry.bb_tree(mesh, 3)
    else:
        tree = dolfinx.geometry.BoundingBoxTree(mesh, 3)
    candidates = dolfinx.geometry.compute_collisions(tree, X)
    colliding = dolfinx.geometry.compute_colliding_cells(mesh, candidates, X)
    owned = mesh.topology.index_map(3).size_local
    cells = np.full(len(X), -1, np.int32)
    for k in range(len(X)):
        links = [c for c in colliding.links(k) if c < owned]
        if links:
            cells[k] = links[0]
    return cells


def _reference(mesh, cells: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Coordinates [np, 3] of the points X in the reference tetrahedron of their (affine) cells;
    zero where the cell is -1."""
    nodes = compat.geometry_dofmap(mesh)
    x = mesh.geometry.x[:, :3]
    ref = np.zeros((len(X), 3))
    for k, cell in enumerate(cells):
        if cell >= 0:
            corner = x[nodes[cell]]
            ref[k] = np.linalg.solve((corner[1:] - corner[0]).T, X[k] - corner[0])
    return ref


def _prepare(disc, X: np.ndarray) -> tuple:
    """(owned cells [np], owner rank [np], compiled expression of u, F, θ) of the points X."""
    mesh, comm = disc.mesh, disc.comm
    cells = _owned_cells(mesh, X)
    found = np.where(cells >= 0, comm.rank, comm.size)
    owner = np.empty_like(found)
    comm.Allreduce(found, owner, op=MPI.MIN)
    if (owner == comm.size).any():
        raise ValueError(f"points outside the mesh: {X[owner == comm.size].tolist()}")
    mine = np.flatnonzero(owner == comm.rank)
    local = np.zeros((len(X), 3))
    local[mine] = _reference(mesh, cells[mine], X[mine])
    reference = np.empty_like(local)
    comm.Allreduce(local, reference, op=MPI.SUM)     # every rank compiles the same expression
    F = ufl.Identity(3) + ufl.grad(disc.u)
    pressure = disc.mixed.p if disc.mixed is not None else 0.0 * disc.theta
    expr = ufl.as_vector([*(disc.u[i] for i in range(3)),
                          *(F[i, j] for i in range(3) for j in range(3)), disc.theta,
                          pressure])
    return cells, owner, dolfinx.fem.Expression(expr, reference)


def at_points(disc, u: np.ndarray, X: np.ndarray) -> dict:
    """{"u": [np, 3] (mm), "F": [np, 3, 3] = I + ∇u, "theta": [np], "pressure": [np] (the
    mixed formulation's element pressure p_e of the containing cell, MPa; 0 in the
    displacement one)} at reference points
    X [np, 3] (mm) inside the mesh of the DolfinxDiscretization `disc` for its owned dofs u;
    the same on every rank (collective). The cells and the expression are kept per `disc`."""
    X = np.ascontiguousarray(np.asarray(X, float).reshape(-1, 3))
    kept = _PREPARED.get(disc)
    if kept is None or not np.array_equal(kept[0], X):
        kept = _PREPARED[disc] = (X.copy(), *_prepare(disc, X))
    _, cells, owner, compiled = kept
    disc._load(u)
    comm = disc.comm
    mine = np.flatnonzero(owner == comm.rank)
    values = np.zeros((len(X), 14))
    if len(mine):
        table = np.asarray(compiled.eval(cells[mine])).reshape(len(mine), len(X), 14)
        values[mine] = table[np.arange(len(mine)), mine]
    total = np.empty_like(values)
    comm.Allreduce(values, total, op=MPI.SUM)
    return {"u": total[:, :3], "F": total[:, 3:12].reshape(-1, 3, 3), "theta": total[:, 12],
            "pressure": total[:, 13]}
