"""Point evaluation on the scikit-fem backend: the displacement, its gradient and θ at reference
points, from the basis functions of the element containing each point (scikit-fem's
`Basis` restricted to that element, with the point as its one quadrature point)."""

from __future__ import annotations

import numpy as np
from skfem import Basis, ElementTetP1

from netdsl.meshes import TetMesh

from .space import ELEMENTS


def _values(basis: Basis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dofs [n], values [n], gradients [n, 3]) of a one-element, one-point basis."""
    functions = [basis.basis[a][0] for a in range(len(basis.basis))]
    return (basis.element_dofs[:, 0], np.array([f[0, 0] for f in functions]),
            np.array([f.grad[:, 0, 0] for f in functions]))


def at_points(space, u: np.ndarray, theta: np.ndarray, X: np.ndarray,
              element_pressure=None) -> dict:
    """{"u": [np, 3] (mm), "F": [np, 3, 3] = I + ∇u, "theta": [np], "pressure": [np]} at
    reference points X [np, 3] (mm) inside the mesh of `space` (a LagrangeSpace) for vector
    dofs u [3N] and vertex θ [nv]; "pressure" is element_pressure(u)[cell] of the containing
    cell (the mixed formulation's p_e, MPa), 0 without it."""
    mesh = space.mesh
    X = np.asarray(X, float).reshape(-1, 3)
    cells = TetMesh(mesh.p.T, mesh.t.T).locate(X)
    if (cells < 0).any():
        raise ValueError(f"points outside the mesh: {X[cells < 0].tolist()}")
    reference = mesh.mapping().invF(X.T[:, :, None], tind=cells)          # [3, np, 1]
    U, F, th = np.empty((len(X), 3)), np.empty((len(X), 3, 3)), np.empty(len(X))
    ue = u.reshape(-1, 3)
    for k, cell in enumerate(cells):
        rule = (reference[:, k, :], np.ones(1))
        dofs, N, dN = _values(Basis(mesh, ELEMENTS[space.order](), quadrature=rule,
                                    elements=np.array([cell])))
        U[k] = N @ ue[dofs]
        F[k] = np.eye(3) + ue[dofs].T @ dN
        vertices, N1, _ = _values(Basis(mesh, ElementTetP1(), quadrature=rule,
                                        elements=np.array([cell])))
        th[k] = N1 @ theta[vertices]
    pressure = (np.zeros(len(X)) if element_pressure is None
                else element_pressure(u)[cells])
    return {"u": U, "F": F, "theta": th, "pressure": pressure}
