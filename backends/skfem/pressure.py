"""Follower pressure on P1 or P2 triangle facets: residual p ∫ δu · n da and its exact tangent.

The deformed area vector is n da = s (x,ξ1 × x,ξ2) dξ over the reference triangle, where x is the
current position interpolated by the 3 (P1) or 6 (P2) facet nodes and s = ±1 makes n point out
of the body.
This equals J F⁻ᵀ N dA. A positive pressure p (MPa) pushes against the outward normal (into the
body): on a tube's inner wall it pushes the wall outward. Residual convention R = R_int + R_p with
R_p,a = p ∫ φ_a n da, so the load enters as a traction −p n.
"""

from __future__ import annotations

import numba
import numpy as np
from skfem import ElementTriP1, ElementTriP2
from skfem.quadrature import get_quadrature
from skfem.refdom import RefTri


def triangle_rule(order: int = 4, element_order: int = 2):
    """φ[n,nq], dφ[n,2,nq], w[nq] of ElementTriP1 (n = 3) or ElementTriP2 (n = 6) on the
    reference triangle, with a rule exact to degree `order`.

    Node order: vertices 0, 1, 2, then (P2) midpoints of edges (0,1), (1,2), (0,2).
    """
    X, w = get_quadrature(RefTri, order)
    elem = {1: ElementTriP1, 2: ElementTriP2}[element_order]()
    n = 3 * element_order
    phi = np.empty((n, X.shape[1]))
    dphi = np.empty((n, 2, X.shape[1]))
    for i in range(n):
        v, g = elem.lbasis(X, i)
        phi[i], dphi[i] = v, g
    return phi, dphi, w


@numba.njit(parallel=True, cache=True)
def pressure_kernel(x, sign, phi, dphi, w, p, tangent, rf, kf):
    """x[nf,n,3] current node positions (mm), sign[nf]; rf[nf,3n] out; kf[nf,3n,3n] out."""
    nf, nn, nq = x.shape[0], x.shape[1], w.shape[0]
    for f in numba.prange(nf):
        a = np.empty(3)
        b = np.empty(3)
        v = np.empty(3)
        for r in range(3 * nn):
            rf[f, r] = 0.0
            if tangent:
                for c in range(3 * nn):
                    kf[f, r, c] = 0.0
        for q in range(nq):
            for i in range(3):
                sa = 0.0
                sb = 0.0
                for m in range(nn):
                    sa += dphi[m, 0, q] * x[f, m, i]
                    sb += dphi[m, 1, q] * x[f, m, i]
                a[i] = sa
                b[i] = sb
            c = p * sign[f] * w[q]
            nda0 = a[1] * b[2] - a[2] * b[1]
            nda1 = a[2] * b[0] - a[0] * b[2]
            nda2 = a[0] * b[1] - a[1] * b[0]
            for m in range(nn):
                rf[f, 3 * m] += c * phi[m, q] * nda0
                rf[f, 3 * m + 1] += c * phi[m, q] * nda1
                rf[f, 3 * m + 2] += c * phi[m, q] * nda2
            if tangent:
                # ∂(a×b)_i/∂x_{m',k} = dφ_m',1 (e_k × b)_i + dφ_m',2 (a × e_k)_i
                for mp in range(nn):
                    d1 = dphi[mp, 0, q]
                    d2 = dphi[mp, 1, q]
                    for k in range(3):
                        k1 = (k + 1) % 3
                        k2 = (k + 2) % 3
                        v[:] = 0.0
                        v[k1] = -d1 * b[k2] + d2 * a[k2]   # (e_k × b) and (a × e_k), cyclic ε
                        v[k2] = d1 * b[k1] - d2 * a[k1]
                        for m in range(nn):
                            cm = c * phi[m, q]
                            for i in range(3):
                                kf[f, 3 * m + i, 3 * mp + k] += cm * v[i]
