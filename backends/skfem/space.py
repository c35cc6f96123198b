"""P1 or P2 vector displacement space on a linear tetrahedral mesh (scikit-fem's public API).

Arrays use mm. Vector dof 3·s + i for scalar dof s (vertices first, then for P2 edges, as
numbered by scikit-fem) and component i.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps
from skfem import Basis, ElementTetP1, ElementTetP2, MeshTet

ELEMENTS = {1: ElementTetP1, 2: ElementTetP2}
CHUNK = 65536       # elements per basis of `LagrangeSpace.chunks` (the built-in fine meshes: one)


def det3(F: np.ndarray) -> np.ndarray:
    """det of each 3×3 matrix of F[..., 3, 3] (the cofactor expansion; several times faster
    than numpy's batched LU for small matrices)."""
    return (F[..., 0, 0] * (F[..., 1, 1] * F[..., 2, 2] - F[..., 1, 2] * F[..., 2, 1])
            - F[..., 0, 1] * (F[..., 1, 0] * F[..., 2, 2] - F[..., 1, 2] * F[..., 2, 0])
            + F[..., 0, 2] * (F[..., 1, 0] * F[..., 2, 1] - F[..., 1, 1] * F[..., 2, 0]))


class LagrangeSpace:
    """Mesh, quadrature data and dof maps for vector Lagrange elements of `order` 1 or 2 on
    `points[nv,3]`, `tets[ne,4]`; n = 4 (P1) or 10 (P2) nodes per tetrahedron.

    Attributes: mesh, basis (scalar), dN[ne,nq,n,3] reference-configuration gradients,
    wdx[ne,nq] quadrature weights × volume (mm³), phi1[ne,nq,4] P1 values at the quadrature
    points, sdofs[ne,n] scalar and edofs[ne,3n] vector dofs, coords[N,3] scalar dof
    locations, vertex_dofs[nv].
    """

    def __init__(self, points: np.ndarray, tets: np.ndarray, quadrature_degree: int = 2,
                 order: int = 2):
        if order not in ELEMENTS:
            raise ValueError(f"element order must be 1 or 2, got {order!r}")
        self.order = order
        points = np.asarray(points, float)
        self.mesh = MeshTet(points.T.copy(), np.asarray(tets, np.int64).T.copy())
        self.basis = Basis(self.mesh, ELEMENTS[order](), intorder=quadrature_degree)
        self.dN = self._gradients(self.basis)
        self.wdx = np.ascontiguousarray(self.basis.dx)
        p1 = Basis(self.mesh, ElementTetP1(), quadrature=(self.basis.X, self.basis.W))
        self.phi1 = np.ascontiguousarray(
            np.stack([np.asarray(p1.basis[k][0]) for k in range(4)], axis=-1))
        self.tets = self.mesh.t.T.copy()                      # P1 dof k of element e
        self.sdofs = np.ascontiguousarray(self.basis.element_dofs.T)   # [ne, n] scalar dofs
        self.edofs = (3 * self.sdofs[:, :, None] + np.arange(3)).reshape(len(self.sdofs), -1)
        self.nscalar = self.basis.N
        self.ndof = 3 * self.nscalar
        self.coords = self.basis.doflocs.T.copy()
        self.vertex_dofs = self.basis.nodal_dofs[0].copy()
        self._edge_keys = None
        self._projector = None
        self._kept: dict[str, list] = {}

    @staticmethod
    def _gradients(basis: Basis) -> np.ndarray:
        g = np.stack([basis.basis[a][0].grad for a in range(len(basis.basis))])  # [n,3,ne,nq]
        return np.ascontiguousarray(g.transpose(2, 3, 0, 1))

    def element_displacements(self, u: np.ndarray) -> np.ndarray:
        """ue[ne,n,3] (C-contiguous): the vector dofs u[3N] element by element, in the element's
        node order (the same for every basis on this mesh and element)."""
        return np.ascontiguousarray(u.reshape(-1, 3)[self.sdofs])

    def gradient_at(self, at, u: np.ndarray, e: slice = slice(None)) -> np.ndarray:
        """F[ne,nq,3,3] = I + ∇u of the elements e (a slice; all by default) for vector dofs
        u[3N]: at this space's quadrature points (`at` is `basis`) or where `at` holds the
        elements' gradients dN [ne,nq,n,3] (1/mm; `chunks`)."""
        ue = np.ascontiguousarray(u.reshape(-1, 3)[self.sdofs[e]])        # [ne,n,3]
        dN = self.dN[e] if at is self.basis else at
        grad = np.matmul(ue.transpose(0, 2, 1)[:, None], dN)  # [ne,1,3,n] @ [ne,nq,n,3]
        grad += np.eye(3)
        return grad

    def chunks(self, key: str, rule: tuple[np.ndarray, np.ndarray]):
        """[(elements slice, P1/P2 basis, P1 basis, gradients dN [ne,nq,n,3])] at the
        quadrature `rule` (points [3, nq], weights [nq]) over chunks of at most CHUNK elements;
        kept under `key` when one chunk covers the mesh (the memory of a large mesh stays that
        of one chunk, a small one builds them once)."""
        if key in self._kept:
            return self._kept[key]
        ne = len(self.sdofs)
        out = []
        for start in range(0, ne, CHUNK):
            idx = np.arange(start, min(ne, start + CHUNK))
            b = Basis(self.mesh, ELEMENTS[self.order](), mapping=self.basis.mapping,
                      quadrature=rule, elements=idx, dofs=self.basis.dofs)
            b1 = Basis(self.mesh, ElementTetP1(), mapping=self.basis.mapping, quadrature=rule,
                       elements=idx)
            out.append((slice(start, start + CHUNK), b, b1, self._gradients(b)))
        if len(out) == 1:
            self._kept[key] = out
        return out

    def facet_ids(self, tris: np.ndarray) -> np.ndarray:
        """scikit-fem facet index of each vertex triple tris[nf,3]; raises ValueError if absent."""
        nv = self.mesh.p.shape[1]
        key = lambda f: (f[0].astype(np.int64) * nv + f[1]) * nv + f[2]  # noqa: E731
        fk = key(np.sort(self.mesh.facets, axis=0))
        order = np.argsort(fk)
        q = key(np.sort(np.asarray(tris, np.int64), axis=1).T)
        pos = np.searchsorted(fk[order], q).clip(0, fk.size - 1)
        found = fk[order][pos] == q
        if not found.all():
            raise ValueError(f"{(~found).sum()} boundary triangles are not facets of the mesh")
        return order[pos]

    def facet_scalar_dofs(self, tris: np.ndarray) -> np.ndarray:
        """Scalar dofs per triangle: its vertices in given order [nf,3] for P1; for P2 [nf,6],
        then the midpoints of edges (0,1), (1,2), (0,2) (ElementTriP2 node order)."""
        tris = np.asarray(tris, np.int64)
        if self.order == 1:
            return self.vertex_dofs[tris]
        nv = self.mesh.p.shape[1]
        if self._edge_keys is None:
            e = np.sort(self.mesh.edges, axis=0)
            k = e[0].astype(np.int64) * nv + e[1]
            self._edge_keys = (k, np.argsort(k))
        k, order = self._edge_keys

        def edge_dof(a, b):
            q = np.minimum(a, b) * nv + np.maximum(a, b)
            idx = order[np.searchsorted(k[order], q)]
            return self.basis.edge_dofs[0][idx]

        verts = self.vertex_dofs[tris]
        mids = [edge_dof(tris[:, 0], tris[:, 1]), edge_dof(tris[:, 1], tris[:, 2]),
                edge_dof(tris[:, 0], tris[:, 2])]
        return np.column_stack([verts] + mids)

    def outward_sign(self, tris: np.ndarray) -> np.ndarray:
        """±1 per triangle so that sign·(x1−x0)×(x2−x0) points out of its (boundary) element."""
        tris = np.asarray(tris, np.int64)
        elem = self.mesh.f2t[0, self.facet_ids(tris)]
        p = self.mesh.p.T
        x0, x1, x2 = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
        nrm = np.cross(x1 - x0, x2 - x0)
        centroid = p[self.mesh.t[:, elem].T].mean(axis=1)
        return np.sign(np.einsum("fi,fi->f", nrm, (x0 + x1 + x2) / 3 - centroid))

    def lumped_projection(self, values_q: np.ndarray) -> np.ndarray:
        """Vertex values [nv, ...] of quadrature values [ne,nq,...] by lumped-mass L2 projection
        onto P1: v_i = ∫ φ_i f dV / ∫ φ_i dV (one sparse product with the operator built on
        first use)."""
        nv = self.mesh.p.shape[1]
        if self._projector is None:
            w = self.phi1 * self.wdx[:, :, None]                        # [ne,nq,4]
            ne, nq = w.shape[:2]
            rows = np.broadcast_to(self.tets[:, None, :], w.shape).ravel()
            cols = np.broadcast_to(np.arange(ne * nq).reshape(ne, nq, 1), w.shape).ravel()
            op = sps.csr_matrix((w.ravel(), (rows, cols)), shape=(nv, ne * nq))
            self._projector = sps.diags(1.0 / np.asarray(op.sum(axis=1)).ravel()) @ op
        flat = values_q.reshape(values_q.shape[0] * values_q.shape[1], -1)
        return (self._projector @ flat).reshape((nv,) + values_q.shape[2:])
