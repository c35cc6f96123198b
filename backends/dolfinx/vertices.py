"""Map between the caller's vertex and triangle numbering and a (distributed) dolfinx mesh.

DOLFINx reorders (and in parallel distributes) vertices, geometry nodes and dofs. The caller's
numbering is recovered from `mesh.geometry.input_global_indices`; a P1 dof and a geometry node
are matched cell by cell, since both list a cell's vertices in the same reference order.
Arrays handed in and out are always complete and in input order on every rank.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from . import compat

# Local vertex pairs of the 6 edges of a tetrahedron in basix's reference order (P2 edge dofs).
_TET_EDGES = np.array([[2, 3], [1, 3], [1, 2], [0, 3], [0, 2], [0, 1]])


class VertexMap:
    """Input vertex ids of a mesh's local vertices, P1 dofs and facets."""

    def __init__(self, mesh, num_vertices: int):
        if float(num_vertices) ** 3 >= 2.0**63:
            raise ValueError("too many vertices for 64-bit triangle keys")
        self.mesh, self.nv = mesh, int(num_vertices)
        self._node_input = np.asarray(mesh.geometry.input_global_indices, np.int64)
        self._geom = compat.geometry_dofmap(mesh)
        self._p1_ids: dict[int, tuple] = {}

    def p1_input_ids(self, V) -> np.ndarray:
        """Input vertex id of every local (owned + ghost) dof block of a P1 space V (computed
        once per space: `to_local` and `to_input` run every time step)."""
        if id(V) not in self._p1_ids:
            self._p1_ids[id(V)] = (V, self._compute_p1_input_ids(V))   # V kept: id stays unique
        return self._p1_ids[id(V)][1]

    def _compute_p1_input_ids(self, V) -> np.ndarray:
        dofs = compat.cell_table(V.dofmap.list, 4)
        n = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
        ids = np.full(n, -1, np.int64)
        ids[dofs] = self._node_input[self._geom]
        ids.setflags(write=False)
        return ids

    def to_local(self, V, values: np.ndarray) -> np.ndarray:
        """Input-ordered values[nv] or [nv, bs] as the local dof array of P1 space V."""
        return np.asarray(values, np.float64)[self.p1_input_ids(V)].ravel()

    def to_input(self, V, owned: np.ndarray) -> np.ndarray:
        """Owned dof values of P1 space V (flat, block size bs) as a full [nv] / [nv, bs]
        input-ordered array on every rank."""
        bs = V.dofmap.index_map_bs
        n_owned = V.dofmap.index_map.size_local
        out = np.zeros((self.nv, bs))
        out[self.p1_input_ids(V)[:n_owned]] = np.asarray(owned).reshape(n_owned, bs)
        self.mesh.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out[:, 0] if bs == 1 else out

    def dof_keys(self, V) -> np.ndarray:
        """A numbering-independent key of every local (owned + ghost) dof block of a P1 or P2
        space V: i·nv + i for the dof at input vertex i and (P2) a·nv + b for the dof on the
        edge between input vertices a < b."""
        width = 10 if V.ufl_element().degree() == 2 else 4
        dofs = compat.cell_table(V.dofmap.list, width)
        ids = self._node_input[self._geom]                       # [ncells, 4] input vertex ids
        pairs = np.concatenate([np.stack([ids, ids], axis=-1), ids[:, _TET_EDGES]],
                               axis=1)[:, :width]
        pairs.sort(axis=-1)
        n = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
        keys = np.empty(n, np.int64)
        keys[dofs] = pairs[..., 0] * self.nv + pairs[..., 1]
        return keys

    def gather_blocks(self, V, owned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(keys [N] sorted, values [N, bs]) of the owned dof blocks of V on all ranks, from
        this rank's owned values [n_owned·bs]: independent of DOLFINx's numbering and of the
        number of ranks (`dof_keys`). Collective."""
        n_owned, bs = V.dofmap.index_map.size_local, V.dofmap.index_map_bs
        keys = np.concatenate(self.mesh.comm.allgather(self.dof_keys(V)[:n_owned]))
        order = np.argsort(keys)
        values = np.concatenate(self.mesh.comm.allgather(owned.reshape(n_owned, bs)))
        return keys[order], values[order]

    def owned_blocks(self, V, keys: np.ndarray, values: np.ndarray) -> np.ndarray:
        """This rank's owned dof values [n_owned·bs] of V from `gather_blocks` (keys, values),
        possibly gathered with another number of ranks; ValueError for another mesh's keys."""
        mine = self.dof_keys(V)[:V.dofmap.index_map.size_local]
        pos = np.searchsorted(keys, mine).clip(0, len(keys) - 1)
        if not np.array_equal(keys[pos], mine):
            raise ValueError("the saved state belongs to another mesh")
        return np.asarray(values, np.float64)[pos].ravel()

    def facets(self, triangles: np.ndarray, owned_only: bool = False) -> np.ndarray:
        """Sorted local facet indices of the given triangles [nf, 3] (input vertex ids), all
        local ones (for Dirichlet dofs) or only owned ones (for surface integrals).

        Raises ValueError if some triangle is not a facet of the mesh (counted over owned
        facets of all ranks).
        """
        tdim = self.mesh.topology.dim
        top = self.mesh.topology
        top.create_connectivity(tdim, 0)
        top.create_connectivity(tdim - 1, 0)
        c2v = compat.cell_table(top.connectivity(tdim, 0), 4)
        vertex_input = np.empty(top.index_map(0).size_local + top.index_map(0).num_ghosts,
                                np.int64)
        vertex_input[c2v] = self._node_input[self._geom]
        f2v = compat.cell_table(top.connectivity(tdim - 1, 0), 3)
        have = self._keys(vertex_input[f2v])
        want = np.unique(self._keys(np.asarray(triangles, np.int64).reshape(-1, 3)))
        local = np.flatnonzero(np.isin(have, want)).astype(np.int32)
        n_owned = top.index_map(tdim - 1).size_local
        found = self.mesh.comm.allreduce(int((local < n_owned).sum()), op=MPI.SUM)
        if found != len(want):
            raise ValueError(f"{len(want) - found} of {len(want)} boundary triangles are not "
                             "facets of the mesh")
        return local[local < n_owned] if owned_only else local

    def _keys(self, tris: np.ndarray) -> np.ndarray:
        s = np.sort(tris, axis=1)
        return (s[:, 0] * self.nv + s[:, 1]) * self.nv + s[:, 2]
