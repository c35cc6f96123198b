"""Quasi-static kinematic growth mechanics (F = Fe·Fg, a strain energy of `netdsl.mechanics.laws`,
neo-Hookean by default) with P2 (or P1) tetrahedra.

Units: mm, MPa, N. θ is a P1 field given at the mesh vertices.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from skfem import Basis

from netdsl.backend import SolveInfo
from netdsl.errors import SolverError
from netdsl.mechanics import laws
from netdsl.mechanics.material import GROWTH_KINDS
from netdsl.mechanics.krylov import factor_direction
from netdsl.mechanics.newton import FRESH, KEPT, KRYLOV, NewtonOptions, newton
from netdsl.mechanics.predictor import advance_history, path_weights

from .assembly import CsrPattern, kernels
from .linsolve import default_solver_name, make_linear_solver, rigid_body_modes
from .pressure import pressure_kernel, triangle_rule
from .space import ELEMENTS, LagrangeSpace, det3


class GrowthMechanics:
    """Growth-driven finite-strain equilibrium on a tetrahedral mesh.

    points[nv,3] (mm), tets[ne,4] vertex ids, boundary_facets {name: int[nf,3] vertex ids}.
    growth "line" | "area" | "volume" | "transverse" along unit `direction` (a vector, or a
    `netdsl.mechanics.directions.DirectionField` of the reference coordinates evaluated at the
    quadrature points); c1, K in MPa (docs/theory.md §2.3) for the default neo-Hookean law, or
    `law` a `netdsl.mechanics.laws.Law` (its parameter values are used, c1 and K ignored) with
    `fibres` = (a0, b0) direction fields of its fibre families (I4, I6, I8). `prestretch` =
    (λ, d): the reference configuration is the natural state stretched by λ along the unit
    d (a vector or DirectionField), so Fe = F Gp Fg⁻¹ with Gp = I + (λ − 1) d⊗d, Jg = det Fg / λ
    and the fibres a = Fg Gp⁻¹ a0 normalised (e.g. an artery held at its in vivo axial stretch).
    rollers {facet set: component} sets that displacement component to 0; `fixed` facet sets
    have u = 0; `pressure_surface` names the facet set carrying a follower pressure (pushing
    against the outward normal of the body, e.g. a tube's inner wall outward).
    linear_solver: "pardiso" (default if installed), "superlu", "amg-cg", "amg-gmres".
    reuse_factorization (default True), refactor_ratio, rtol, itol, max_iterations,
    max_line_search, krylov (FGMRES iterations allowed on a kept factor; 0: modified Newton
    only), krylov_rtol: Newton with factorization reuse as in `netdsl.mechanics.newton`. PARDISO
    factors the tangent's symmetric part (LDLᵀ: the tangent is symmetric without a follower
    pressure, nearly so with one), FGMRES corrects for the rest.
    element_order 2 (default, P2) or 1 (P1) for the displacement. quadrature_degree 2 = 4-point
    rule (exact for the small-strain P2 stiffness).
    atol (N) defaults to 1e-12·2c1·L² (L = largest mesh extent, mm). `newton_options` may be
    replaced between solves.
    """

    def __init__(self, points, tets, boundary_facets, growth="line", direction=(0, 0, 1),
                 c1=1.6667, K=1.0, rollers=None, fixed=(), pressure_surface=None, *,
                 quadrature_degree=2, linear_solver=None, reuse_factorization=True,
                 refactor_ratio=0.1, rtol=1e-10, itol=1e-9, atol=None, max_iterations=30,
                 max_line_search=8, element_order=2, law=None, fibres=None, predictor=True,
                 krylov=0, krylov_rtol=1e-6, prestretch=None):
        self.law = law if law is not None else laws.neo_hookean(c1, K)
        self._field = direction if callable(direction) else None
        if self._field is None:
            n = np.asarray(direction, float)
            self.direction = n / np.linalg.norm(n)
        else:
            self.direction = None
        self.growth = growth
        self.c1 = self.law.parameter("c1") if "c1" in self.law.params else float(c1)
        self.K = self.law.parameter("K") if "K" in self.law.params else float(K)
        self._p = np.array(self.law.values, float)
        self._fibres = fibres
        self._prestretch = prestretch
        self._kernels = kernels(self.law)
        self.space = sp_ = LagrangeSpace(points, tets, quadrature_degree, element_order)
        self._points = np.asarray(points, float)
        extent = np.ptp(self._points, axis=0).max()
        if "c1" in self.law.params:
            modulus = 2 * self.c1
        else:                             # the small-strain shear modulus of the law
            from netdsl.mechanics.material import law_stress
            modulus = abs(law_stress(self.law, np.eye(3))[1][0, 1, 0, 1]) or 1.0
        atol = 1e-12 * modulus * extent**2 if atol is None else atol
        self.newton_options = NewtonOptions(rtol=rtol, itol=itol, atol=atol,
                                      max_iterations=max_iterations,
                                      max_line_search=max_line_search,
                                      reuse=reuse_factorization, refactor_ratio=refactor_ratio,
                                      krylov=krylov, krylov_rtol=krylov_rtol)
        self._constrained = self._dirichlet_dofs(boundary_facets, rollers or {}, fixed)
        self._free = np.ones(sp_.ndof, bool)
        self._free[self._constrained] = False
        blocks = [sp_.sdofs]
        self._pdofs = None
        if pressure_surface is not None:
            tris = np.asarray(boundary_facets[pressure_surface], np.int64)
            sd = sp_.facet_scalar_dofs(tris)
            self._pdofs = (3 * sd[:, :, None] + np.arange(3)).reshape(len(sd), -1)
            self._pX = sp_.coords[sd]                                  # [nf,3 or 6,3]
            self._psign = sp_.outward_sign(tris).astype(float)
            self._prule = triangle_rule(4, element_order)
            blocks.append(sd)
        self._pattern = CsrPattern(sp_.nscalar, blocks, self._constrained)
        self._solver_name = linear_solver or default_solver_name()
        B = rigid_body_modes(sp_.coords, self._free) if "amg" in self._solver_name else None
        self._solver = make_linear_solver(self._solver_name, near_null_space=B, symmetric=True)
        self._factored = False
        self._factor_stats = {}
        ne, nq = sp_.wdx.shape
        nd = sp_.edofs.shape[1]
        self._re, self._ke = np.empty((ne, nd)), np.empty((ne, nd, nd))
        self._jmin = np.empty(ne)
        self._qc = np.empty((ne, nq, 2))   # J, tr σ at the quadrature points of the last assembly
        self._qc_at = None                  # the displacement array they belong to
        self._G, self._Jg = np.empty((ne, nq, 3, 3)), np.ones((ne, nq))
        if growth not in GROWTH_KINDS:
            raise ValueError(f"growth must be one of {GROWTH_KINDS}, got {growth!r}")
        self._kind = GROWTH_KINDS.index(growth)
        Xq = np.einsum("eqk,ekd->eqd", sp_.phi1, self._points[sp_.tets])      # [ne,nq,3] mm
        self._n, self._a0, self._b0, self._Gp = self._directions(Xq.reshape(-1, 3))
        self._fa, self._fb = np.empty((ne, nq, 3)), np.empty((ne, nq, 3))   # grown: Fg a0, Fg b0
        self._fill_growth(np.ones(ne * nq))
        self.u = np.zeros(sp_.ndof)
        self._u_converged = self.u.copy()
        self.theta_vertices = np.ones(sp_.mesh.p.shape[1])
        self.pressure = 0.0
        self._volume_basis = None
        self._extremes_bases = None
        self.predictor = predictor
        self._history = []          # (theta, pressure, u) of the last converged states before
                                    # the current one, oldest first (at most 2)
        self._start = None          # (R, min det F) at the predicted u, for Newton's first residual

    def _directions(self, X: np.ndarray):
        """Growth direction n, fibre directions a0, b0 of the natural state [M,3] (zero: no
        family) and the prestretch Gp [M,3,3] (None without one) at reference points X [M,3]."""
        m = len(X)
        n = (np.ascontiguousarray(np.broadcast_to(self.direction, (m, 3)))
             if self._field is None else np.ascontiguousarray(self._field(X)))
        a, b = np.zeros((m, 3)), np.zeros((m, 3))
        if self._fibres is not None:
            fa, fb = self._fibres
            if fa is not None:
                a = np.ascontiguousarray(fa(X))
            if fb is not None:
                b = np.ascontiguousarray(fb(X))
        if self._prestretch is None:
            return n, a, b, None
        lam, d = self._prestretch
        d = d(X) if callable(d) else np.broadcast_to(np.asarray(d, float) / np.linalg.norm(d),
                                                     (m, 3))
        dd = np.einsum("mi,mj->mij", d, d)
        unstretch = np.eye(3) + (1 / lam - 1) * dd                  # Gp⁻¹
        a, b = (np.einsum("mij,mj->mi", unstretch, v) for v in (a, b))
        for v in (a, b):
            norm = np.linalg.norm(v, axis=1, keepdims=True)
            np.divide(v, norm, out=v, where=norm > 0)
        return n, a, b, np.eye(3) + (lam - 1) * dd

    def _dirichlet_dofs(self, facets, rollers, fixed):
        dofs = []
        for name, comp in rollers.items():
            s = np.unique(self.space.facet_scalar_dofs(facets[name]))
            dofs.append(3 * s + int(comp))
        for name in fixed:
            s = np.unique(self.space.facet_scalar_dofs(facets[name]))
            dofs.append((3 * s[:, None] + np.arange(3)).ravel())
        return np.unique(np.concatenate(dofs)) if dofs else np.zeros(0, np.int64)

    # -- assembly ---------------------------------------------------------------------------
    def assemble(self, u: np.ndarray, tangent: bool = True):
        """Residual R[3N] (N, zero on constrained dofs), tangent CSR (or None), min det F."""
        sp_ = self.space
        self._kernels.element_kernel(sp_.dN, sp_.wdx, u.reshape(-1, 3), sp_.sdofs, self._G,
                                     self._Jg, self._p, self._fa, self._fb, tangent, self._re,
                                     self._ke, self._jmin, self._qc)
        self._qc_at = u
        R = np.bincount(sp_.edofs.ravel(), self._re.ravel(), minlength=sp_.ndof)
        blocks = [self._ke]
        if self._pdofs is not None and self.pressure != 0.0:
            x = self._pX + u[self._pdofs].reshape(self._pX.shape)
            nf, nd = self._pdofs.shape
            rf, kf = np.empty((nf, nd)), np.empty((nf, nd, nd))
            phi, dphi, w = self._prule
            pressure_kernel(x, self._psign, phi, dphi, w, self.pressure, tangent, rf, kf)
            R += np.bincount(self._pdofs.ravel(), rf.ravel(), minlength=sp_.ndof)
            blocks.append(kf)
        R[self._constrained] = 0.0
        Kmat = self._pattern.matrix(blocks) if tangent else None
        return R, Kmat, float(self._jmin.min())

    def set_growth(self, theta_vertices: np.ndarray) -> None:
        """Interpolate vertex θ[nv] to the quadrature points and update Fg⁻¹, Jg there."""
        theta = np.asarray(theta_vertices, float)
        if theta.shape != self.theta_vertices.shape:
            raise ValueError(f"theta has shape {theta.shape}, expected {self.theta_vertices.shape}")
        if not np.all(np.isfinite(theta)) or theta.min() <= 0.0:
            raise SolverError(f"growth stretch theta must be finite and > 0 (min {theta.min():g})")
        sp_ = self.space
        self._fill_growth(np.einsum("eqk,ek->eq", sp_.phi1, theta[sp_.tets]).ravel())
        self._qc_at = None
        self.theta_vertices = theta.copy()

    def _fill_growth(self, theta_q: np.ndarray) -> None:
        """Fg⁻¹, Jg and the grown fibre directions at the quadrature points from θ there."""
        self._grow(theta_q, self._n, self._a0, self._b0, self._Gp, self._G.reshape(-1, 3, 3),
                   self._Jg.reshape(-1), self._fa.reshape(-1, 3), self._fb.reshape(-1, 3))

    def _grow(self, theta, n, a0, b0, Gp, G, Jg, a, b) -> None:
        """G = Gp Fg⁻¹ [M,3,3], Jg = det Fg / λ [M] and fibres a, b [M,3] (out) at M points
        from θ, n, a0, b0 and Gp of `_directions`."""
        self._kernels.growth_fill(self._kind, theta, n, a0, b0, G, Jg, a, b)
        if Gp is not None:
            G[:] = np.einsum("mij,mjk->mik", Gp, G)
            Jg /= self._prestretch[0]

    # -- Newton -----------------------------------------------------------------------------
    def solve(self, theta_vertices, pressure: float = 0.0, revision: bool = False
              ) -> SolveInfo:
        """Equilibrium for vertex θ[nv] and pressure (MPa), Newton from the current state;
        `revision`: it re-solves the step that gave the current state (`MechanicsSolver`).

        Raises SolverError (state restored to the last converged one) on non-convergence, NaN,
        or det F ≤ 0 in every line-search trial.
        """
        old = (self.theta_vertices.copy(), self.pressure)
        try:
            self.set_growth(theta_vertices)
            self.pressure = float(pressure)
            options = self._predict(old) if self.predictor else self.newton_options
            info = self._newton(options)
        except SolverError:
            self.u = self._u_converged.copy()
            self.pressure = old[1]
            self.set_growth(old[0])
            raise
        self._history = advance_history(self._history, (*old, self._u_converged),
                                        (self.theta_vertices, self.pressure), revision)
        self._u_converged = self.u.copy()
        return info

    def _predict(self, current) -> NewtonOptions:
        """Start Newton from u extrapolated from the last converged states
        (`netdsl.mechanics.predictor.path_weights`: along the growth path at this pressure, or
        along the load path at this θ during the pressure ramp; quadratic from three, else
        linear from two): the first of them that is admissible (det F > 0, a finite
        residual), else the current state u₁. The residual at u₁ is not assembled (one
        assembly per solve saved): the extrapolated start removes most of it (median 98 % in
        the two-way graft case 4) and was worse than u₁ in 6 of 133 solves there, none in the
        other paper cases. The residual tolerance is rtol·‖R‖ at the start."""
        options = self.newton_options
        states = [*self._history, (*current, self.u)]
        first, trials = path_weights([st[:2] for st in states], self.theta_vertices,
                                     self.pressure)
        states = states[first:]
        for w in trials:
            trial = sum(wk * st[2] for wk, st in zip(w, states))
            Rt, _, jt = self.assemble(trial, tangent=False)
            rt = np.linalg.norm(Rt)
            if jt > 0 and np.isfinite(rt):
                self.u, self._start = trial, (Rt, jt)
                return replace(options, atol=max(options.atol, options.rtol * rt))
        return options

    def _newton(self, options: NewtonOptions | None = None) -> SolveInfo:
        options = options or self.newton_options
        system = _NewtonSystem(self, options)
        info = newton(system, options)
        return replace(info, time_assembly=system.time_assembly, time_solve=system.time_solve)

    # -- checkpoints ------------------------------------------------------------------------
    def state(self) -> dict:
        """The converged state as arrays: displacement dofs, vertex theta, pressure (MPa)."""
        state = {"u": self._u_converged.copy(), "theta": self.theta_vertices.copy(),
                 "pressure": np.array([self.pressure])}
        for k, (theta, pressure, u) in enumerate(reversed(self._history)):
            key = "previous" if k == 0 else "previous2"      # the predictor's earlier states
            state.update({f"{key}_theta": theta.copy(), f"{key}_pressure": np.array([pressure]),
                          f"{key}_u": u.copy()})
        return state

    def restore(self, state: dict) -> None:
        """Continue from a `state()`; the next Newton solve starts with a fresh factorization."""
        self.u = np.asarray(state["u"], float).copy()
        self._u_converged = self.u.copy()
        self.pressure = float(state["pressure"][0])
        self.set_growth(state["theta"])
        self._factored = False
        self._history = [(np.asarray(state[f"{key}_theta"], float).copy(),
                          float(state[f"{key}_pressure"][0]),
                          np.asarray(state[f"{key}_u"], float).copy())
                         for key in ("previous2", "previous") if f"{key}_u" in state]

    # -- output -----------------------------------------------------------------------------
    def vertex_fields(self, names=None) -> dict:
        """Vertex fields: "u"[nv,3] (mm, nodal values), and by lumped-mass L2 projection onto P1
        of quadrature values: "J", "Je", "Jg", "tr_sigma" [nv] and "sigma" [nv,6] (MPa; Voigt
        order xx, yy, zz, yz, xz, xy). With `names` within {"J", "tr_sigma"} only those two (the
        coupling's inputs at the steps between outputs), projected from the quadrature values
        the last assembly left when it was at this u (Newton's last residual), else computed."""
        sp_ = self.space
        if names is not None and set(names) <= {"J", "tr_sigma"}:
            q = self._qc
            if self._qc_at is not self.u:         # not the state of the last assembly
                q = np.empty_like(self._qc)
                self._kernels.coupling_fill(sp_.dN, self.u.reshape(-1, 3), sp_.sdofs, self._G,
                                            self._Jg, self._p, self._fa, self._fb, q)
            v = sp_.lumped_projection(q)
            return {"J": v[:, 0], "tr_sigma": v[:, 1]}
        F = sp_.gradient_at(sp_.basis, self.u)                       # [ne,nq,3,3]
        P = np.empty_like(F)
        self._kernels.stress_fill(F.reshape(-1, 3, 3), self._G.reshape(-1, 3, 3),
                                  self._Jg.reshape(-1), self._p, self._fa.reshape(-1, 3),
                                  self._fb.reshape(-1, 3), P.reshape(-1, 3, 3))
        J = det3(F)
        sig = np.matmul(P, F.transpose(0, 1, 3, 2)) / J[:, :, None, None]
        voigt = np.stack([sig[..., 0, 0], sig[..., 1, 1], sig[..., 2, 2],
                          sig[..., 1, 2], sig[..., 0, 2], sig[..., 0, 1]], axis=-1)
        q = np.concatenate([np.stack([J, J / self._Jg, self._Jg,
                                      voigt[..., :3].sum(axis=-1)], axis=-1), voigt], axis=-1)
        v = sp_.lumped_projection(q)
        return {"u": self.u.reshape(-1, 3)[sp_.vertex_dofs].copy(), "J": v[:, 0], "Je": v[:, 1],
                "Jg": v[:, 2], "tr_sigma": v[:, 3], "sigma": v[:, 4:]}

    def extremes(self) -> dict:
        """Extremes (min, max) of the discrete solution: "J" = det F, "Jg", "theta" and
        "tr_sigma" (MPa) evaluated in every element at its four vertices and at its quadrature
        points, from that element's displacement gradient (no projection, so peaks on edges
        and corners are kept; `MechanicsSolver.extremes`)."""
        if self._extremes_bases is None:
            X, W = self.space.basis.X, self.space.basis.W
            corners = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                                [0.0, 0.0, 0.0, 1.0]])
            rule = (np.hstack([corners, X]), np.concatenate([np.zeros(4), W]))
            mesh = self.space.mesh
            self._extremes_bases = (Basis(mesh, ELEMENTS[self.space.order](), quadrature=rule),
                                    Basis(mesh, ELEMENTS[1](), quadrature=rule))
        b, b1 = self._extremes_bases
        phi = np.stack([np.asarray(b1.basis[k][0]) for k in range(4)], axis=-1)
        theta = np.einsum("eqk,ek->eq", phi, self.theta_vertices[b1.element_dofs.T])
        ne, nm = theta.shape
        G, Jg = np.empty((ne, nm, 3, 3)), np.empty((ne, nm))
        X = np.einsum("eqk,ekd->eqd", phi, self._points[b1.element_dofs.T]).reshape(-1, 3)
        n, a0, b0, Gp = self._directions(X)
        fa, fb = np.empty_like(a0), np.empty_like(b0)
        self._grow(np.ascontiguousarray(theta.ravel()), n, a0, b0, Gp, G.reshape(-1, 3, 3),
                   Jg.reshape(-1), fa, fb)
        q = np.empty((ne, nm, 2))
        self._kernels.coupling_fill(self.space.kept_gradients(b), self.u.reshape(-1, 3),
                                    self.space.sdofs, G, Jg, self._p,
                                    fa.reshape(ne, nm, 3), fb.reshape(ne, nm, 3), q)
        J, tr_sigma = q[..., 0], q[..., 1]
        return {name: (float(v.min()), float(v.max())) for name, v in
                (("J", J), ("Jg", Jg), ("theta", theta), ("tr_sigma", tr_sigma))}

    def volume(self) -> float:
        """Deformed volume ∫ det F dV (mm³), exact for P1/P2 displacements (degree-3 rule)."""
        if self._volume_basis is None:
            self._volume_basis = Basis(self.space.mesh, ELEMENTS[self.space.order](),
                                       intorder=3)
        b = self._volume_basis
        return float((det3(self.space.gradient_at(b, self.u)) * b.dx).sum())


class _NewtonSystem:
    """`netdsl.mechanics.newton.NewtonSystem` over a GrowthMechanics' numpy state (one solve)."""

    def __init__(self, mech: GrowthMechanics, options: NewtonOptions):
        self.mech, self.options = mech, options
        self.du = np.zeros_like(mech.u)
        self.R = self.R_trial = None
        self.u_trial = mech.u
        self.time_assembly = self.time_solve = 0.0
        self.krylov_iterations = 0
        self.factor_stats = mech._factor_stats     # kept across solves (newton's cost rule)
        self._K = None              # the tangent at u of a Krylov solve that ran out of budget

    @property
    def factored(self) -> bool:
        return self.mech._factored

    @factored.setter
    def factored(self, value: bool) -> None:
        self.mech._factored = value

    def residual_norm(self, alpha: float) -> float:
        start, self.mech._start = self.mech._start, None
        self.u_trial = self.mech.u + alpha * self.du if alpha != 0.0 else self.mech.u
        if alpha == 0.0 and self.R is None and start is not None:
            R, jmin = start                 # the predictor assembled it at this very u
        else:
            t0 = time.perf_counter()
            R, _, jmin = self.mech.assemble(self.u_trial, tangent=False)
            self.time_assembly += time.perf_counter() - t0
        self.R_trial = R
        if self.R is None:
            self.R = R
        res = np.linalg.norm(R)
        return res if jmin > 0 and np.isfinite(res) else np.inf

    def direction(self, kind: str) -> float | None:
        mech, solver = self.mech, self.mech._solver
        K, self._K = self._K, None      # u has not moved since that solve: the same tangent
        if K is None and (kind != KEPT or solver.needs_current_matrix):
            t0 = time.perf_counter()
            _, K, _ = mech.assemble(mech.u)
            self.time_assembly += time.perf_counter() - t0
        t0 = time.perf_counter()
        du, self.krylov_iterations, ok = factor_direction(
            kind, K, self.R, solver, self.options.krylov_rtol, self.options.krylov)
        if kind == FRESH:
            mech._factored = True
        self.time_solve += time.perf_counter() - t0
        if not ok:
            self._K = K
            return None
        self.du = du
        return float(np.linalg.norm(self.du))

    def accept(self, alpha: float) -> float:
        self.mech.u = self.u_trial         # the array the last residual was assembled at
        self.R = self.R_trial
        return float(np.linalg.norm(self.mech.u))
