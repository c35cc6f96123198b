"""Template of the scikit-fem element kernels; never imported by itself.

``backends.skfem.assembly.kernels`` binds it to the generated law module of
``netdsl.mechanics.material`` (``netdsl.codegen.cache.bind`` prepends ``from <law module> import
stress_tangent, stress, energy, growth_line, growth_area, growth_volume, growth_transverse``;
one law module per strain energy; for the mixed formulation that of the law's `energy` part
alone, `volumetric_kernel` adding the rest) and loads the text through the
code cache, so numba compiles the law into these kernels and caches them beside the module.
Local element dof order 3·a + i; lengths mm, stresses MPa, residual entries N (MPa·mm²).
"""
import numba
import numpy as np


@numba.njit(parallel=True, cache=True)
def growth_fill(kind, theta_q, n, a0, b0, G, Jg, a, b):
    """Fg⁻¹ G[M,3,3], Jg[M] and the grown unit fibre directions a = Fg a0/|Fg a0|, b [M,3] at
    M points from θ[M], unit directions n[M,3] and reference fibres a0, b0 [M,3] (zero: no
    family); kind indexes GROWTH_KINDS."""
    for m in numba.prange(theta_q.shape[0]):
        if kind == 0:
            Jg[m] = growth_line(theta_q[m], n[m], a0[m], b0[m], G[m], a[m], b[m])  # noqa: F821
        elif kind == 1:
            Jg[m] = growth_area(theta_q[m], n[m], a0[m], b0[m], G[m], a[m], b[m])  # noqa: F821
        elif kind == 2:
            Jg[m] = growth_volume(theta_q[m], n[m], a0[m], b0[m], G[m], a[m], b[m])  # noqa: F821
        else:
            Jg[m] = growth_transverse(theta_q[m], n[m], a0[m], b0[m], G[m], a[m],  # noqa: F821
                                      b[m])


@numba.njit(parallel=True, cache=True)
def stress_fill(F, G, Jg, p, fa, fb, P):
    """P[M,3,3] out: first Piola–Kirchhoff stress at M points from F, G = Fg⁻¹ [M,3,3], Jg[M],
    the law's parameters p and fibre directions fa, fb [M,3]."""
    for m in numba.prange(F.shape[0]):
        stress(F[m], G[m], Jg[m], p, fa[m], fb[m], P[m])  # noqa: F821


@numba.njit(cache=True)
def _deformation(u3, dofs, dN, F):
    """F = I + Σ_a u3[dofs[a]] ⊗ dN[a] (out, 3×3) of one point from the nodal displacements
    u3[N,3] (mm), an element's scalar dofs dofs[n] and its shape-function gradients dN[n,3]
    (1/mm); returns det F."""
    for i in range(3):
        for j in range(3):
            s = 1.0 if i == j else 0.0
            for a in range(dofs.shape[0]):
                s += u3[dofs[a], i] * dN[a, j]
            F[i, j] = s
    return (F[0, 0] * (F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1])
            - F[0, 1] * (F[1, 0] * F[2, 2] - F[1, 2] * F[2, 0])
            + F[0, 2] * (F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0]))


@numba.njit(parallel=True, cache=True)
def coupling_fill(dN, u3, sdofs, G, Jg, p, fa, fb, out):
    """out[ne,nq,2]: J = det F and tr σ = P : F / J (MPa) at the quadrature points, from the
    arguments of `element_kernel` (F from u3, sdofs and dN; tr σ = 0 where det F <= 0)."""
    ne, nq = dN.shape[0], dN.shape[1]
    for e in numba.prange(ne):
        F = np.empty((3, 3))
        P = np.empty((3, 3))
        for q in range(nq):
            det = _deformation(u3, sdofs[e], dN[e, q], F)
            out[e, q, 0] = det
            out[e, q, 1] = 0.0
            if det > 0.0:
                stress(F, G[e, q], Jg[e, q], p, fa[e, q], fb[e, q], P)  # noqa: F821
                s = 0.0
                for i in range(3):
                    for j in range(3):
                        s += P[i, j] * F[i, j]
                out[e, q, 1] = s / det


@numba.njit(cache=True, inline="always")
def _add_tangent(dN, A, w, B, ke):
    """ke[3n,3n] += w ∇δu : A : ∇du at one quadrature point: dN[n,3] the shape-function
    gradients (1/mm), A[3,3,3,3] = ∂P/∂F (MPa), w the weight (mm³), B[n,3,3,3] workspace."""
    nn = dN.shape[0]
    # B[b, i, J, k] = Σ_L A[i, J, k, L] dN_b,L
    for b in range(nn):
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    s = 0.0
                    for l in range(3):
                        s += A[i, j, k, l] * dN[b, l]
                    B[b, i, j, k] = s
    for a in range(nn):
        for i in range(3):
            for b in range(nn):
                for k in range(3):
                    s = 0.0
                    for j in range(3):
                        s += dN[a, j] * B[b, i, j, k]
                    ke[3 * a + i, 3 * b + k] += w * s


@numba.njit(parallel=True, cache=True)
def element_kernel(dN, wdx, u3, sdofs, G, Jg, p, fa, fb, tangent, re, ke, jmin, qc):
    """Element residual re[ne,3n] = ∫ P : ∇δu dV and, if `tangent`, ke[ne,3n,3n] =
    ∫ ∇δu : A : ∇du dV; jmin[ne] = smallest det F at the element's quadrature points (the law is
    skipped where det F ≤ 0); qc[ne,nq,2] the values of `coupling_fill` on the way (J and
    tr σ, MPa). dN[ne,nq,n,3] (1/mm; n = 4 or 10 nodes), wdx[ne,nq] (mm³),
    u3[N,3] (mm) the nodal displacements, sdofs[ne,n] the elements' scalar dofs,
    G[ne,nq,3,3] = Fg⁻¹, Jg[ne,nq]; p the law's parameters (MPa, ...), fa, fb [ne,nq,3] the
    fibre directions at the quadrature points."""
    ne, nq, nn = dN.shape[0], dN.shape[1], dN.shape[2]
    for e in numba.prange(ne):
        F = np.empty((3, 3))
        P = np.empty((3, 3))
        A = np.empty((3, 3, 3, 3))
        B = np.empty((nn, 3, 3, 3))
        for r in range(3 * nn):
            re[e, r] = 0.0
        if tangent:
            for r in range(3 * nn):
                for c in range(3 * nn):
                    ke[e, r, c] = 0.0
        jm = np.inf
        for q in range(nq):
            det = _deformation(u3, sdofs[e], dN[e, q], F)
            jm = min(jm, det)
            qc[e, q, 0] = det
            qc[e, q, 1] = 0.0
            if det <= 0.0:
                continue
            w = wdx[e, q]
            if tangent:
                stress_tangent(F, G[e, q], Jg[e, q], p, fa[e, q], fb[e, q], P, A)  # noqa: F821
            else:
                stress(F, G[e, q], Jg[e, q], p, fa[e, q], fb[e, q], P)  # noqa: F821
            s = 0.0
            for i in range(3):
                for j in range(3):
                    s += P[i, j] * F[i, j]
            qc[e, q, 1] = s / det
            for a in range(nn):
                for i in range(3):
                    s = 0.0
                    for j in range(3):
                        s += P[i, j] * dN[e, q, a, j]
                    re[e, 3 * a + i] += w * s
            if tangent:
                _add_tangent(dN[e, q], A, w, B, ke[e])
        jmin[e] = jm


@numba.njit(cache=True, inline="always")
def _cofactor(F, H):
    """H = det F · F⁻ᵀ (out, 3×3), the cofactor matrix of F: ∂ det F / ∂F."""
    H[0, 0] = F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1]
    H[0, 1] = F[1, 2] * F[2, 0] - F[1, 0] * F[2, 2]
    H[0, 2] = F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0]
    H[1, 0] = F[0, 2] * F[2, 1] - F[0, 1] * F[2, 2]
    H[1, 1] = F[0, 0] * F[2, 2] - F[0, 2] * F[2, 0]
    H[1, 2] = F[0, 1] * F[2, 0] - F[0, 0] * F[2, 1]
    H[2, 0] = F[0, 1] * F[1, 2] - F[0, 2] * F[1, 1]
    H[2, 1] = F[0, 2] * F[1, 0] - F[0, 0] * F[1, 2]
    H[2, 2] = F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]


@numba.njit(cache=True, inline="always")
def _add_pressure_curvature(g, c, ke):
    """ke[3n,3n] += c (g_a,i g_b,k − g_a,k g_b,i): ∇δu : p ∂²J/∂F∂F : ∇du w at one point, with
    g[n,3] = H ∇N_a (H the cofactor of F) and c = w p / det F."""
    nn = g.shape[0]
    for a in range(nn):
        for i in range(3):
            for b in range(nn):
                for k in range(3):
                    ke[3 * a + i, 3 * b + k] += c * (g[a, i] * g[b, k] - g[a, k] * g[b, i])


@numba.njit(parallel=True, cache=True)
def volumetric_kernel(dN, wdx, u3, sdofs, pe, kv, tangent, re, ke):
    """Add the volumetric terms of the mixed formulation (docs/theory.md) to the residual
    re[ne,3n] and, if `tangent`, the tangent ke[ne,3n,3n] of `element_kernel` (the energy part):
    re += p_e b_e, ke += p_e ∫ ∇δu : ∂²J/∂F∂F : ∇du dX + kv_e b_e ⊗ b_e, with
    b_e = ∫ J F⁻ᵀ : ∇N dX over the element's dofs, pe[ne] = U'(Θ_e) (MPa) and
    kv[ne] = U''(Θ_e) / V_e (MPa/mm³); the other arguments are `element_kernel`'s. Points with
    det F ≤ 0 add nothing (the state is inadmissible)."""
    ne, nq, nn = dN.shape[0], dN.shape[1], dN.shape[2]
    for e in numba.prange(ne):
        F = np.empty((3, 3))
        H = np.empty((3, 3))
        g = np.empty((nn, 3))
        b = np.zeros(3 * nn)
        for q in range(nq):
            det = _deformation(u3, sdofs[e], dN[e, q], F)
            if det <= 0.0:
                continue
            _cofactor(F, H)
            w = wdx[e, q]
            for a in range(nn):
                for i in range(3):
                    s = 0.0
                    for j in range(3):
                        s += H[i, j] * dN[e, q, a, j]
                    g[a, i] = s
                    b[3 * a + i] += w * s
            if tangent:
                _add_pressure_curvature(g, w * pe[e] / det, ke[e])
        for r in range(3 * nn):
            re[e, r] += pe[e] * b[r]
        if tangent:
            for r in range(3 * nn):
                for c in range(3 * nn):
                    ke[e, r, c] += kv[e] * b[r] * b[c]
