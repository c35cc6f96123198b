"""Quasi-static kinematic growth mechanics (F = Fe·Fg, neo-Hookean, docs/theory.md §2) with DOLFINx.

P2 (or P1, `element_order`) vector displacement, θ as a P1 field, residual from ∂Ψ/∂F by UFL,
tangent by `ufl.derivative`; Newton with line search and factorization reuse (`netdsl.mechanics.newton`, the same
algorithm as the scikit-fem backend) on PETSc vectors. The tangent is factored by MKL PARDISO
in one process (single precision, the symmetric part, as in the scikit-fem backend) and by
MUMPS under MPI or with ``linear_solver="mumps"`` (Cholesky for the symmetric tangent, LU when
a follower pressure makes it nonsymmetric).
Units: mm, MPa, N. Same API as the scikit-fem backend (`netdsl.backends.skfem`).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import replace

import dolfinx
import numpy as np
import scipy.sparse as sps
import sympy as sp
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from netdsl.backend import SolveInfo
from netdsl.errors import SolverError
from netdsl.codegen.ufl_law import energy_function, ufl_expression
from netdsl.mechanics import laws, material
from netdsl.mechanics import pardiso
from netdsl.mechanics.krylov import factor_direction
from netdsl.mechanics.newton import FRESH, KEPT, KRYLOV, NewtonOptions, newton
from netdsl.mechanics.pardiso import PardisoSolver
from netdsl.mechanics.predictor import advance_history, path_weights

from . import compat
from .vertices import VertexMap

_instances = itertools.count()


def growth_law(growth: str, theta, n):
    """UFL Fg, Fg⁻¹ and Jg for growth stretch θ along unit n (docs/theory.md §2.2), printed
    from the sympy expressions of `netdsl.mechanics.material` (the scikit-fem kernels' source)."""
    th = sp.Symbol("theta", positive=True)
    ns = sp.Matrix(sp.symbols("n0:3", real=True))
    operands = {th: theta, **{ns[i]: n[i] for i in range(3)}}
    Fg, Jg = material.growth_tensor(growth, th, ns)
    G = material.growth_inverse(growth, th, ns)

    def matrix(M):
        return ufl.as_matrix([[ufl_expression(M[i, j], operands) for j in range(3)]
                              for i in range(3)])
    return matrix(Fg), matrix(G), ufl_expression(Jg, operands)


def _grown(Fg, a0):
    """The unit fibre direction a = Fg a0/|Fg a0| of the intermediate configuration."""
    v = Fg * a0
    return v / ufl.sqrt(ufl.dot(v, v))


def kinematics(u, theta, n, growth: str, c1: float, K: float, law=None, a0=None,
               b0=None, prestretch=None) -> dict:
    """UFL expressions: F, J, Je, Jg, P (first Piola-Kirchhoff, MPa), sigma (Cauchy, MPa).

    The strain energy is `law` (`netdsl.mechanics.laws.Law`; default the neo-Hookean with c1,
    K) printed from its sympy expression into UFL (`netdsl.codegen.ufl_law`) in the invariants
    of Ce = FeᵀFe and of the unit fibre vectors a = Fg a0/|Fg a0|, b = Fg b0/|Fg b0| (a0, b0
    unit vectors of the reference configuration, None: no family; a, b depend on θ only, so
    they are fixed in a Newton solve); P = ∂(Jg W)/∂F by `ufl.diff`. `prestretch` (λ, d),
    d a unit UFL vector: the natural state is stretched by λ along d into the reference, so
    Fe = F Gp Fg⁻¹, Gp = I + (λ − 1) d⊗d, Jg = det Fg / λ and a0 ← Gp⁻¹ a0 (as scikit-fem)."""
    law = law if law is not None else laws.neo_hookean(c1, K)
    F = ufl.variable(ufl.Identity(3) + ufl.grad(u))
    Fg, G, Jg = growth_law(growth, theta, n)
    if prestretch is not None:
        lam, d = prestretch
        dd = ufl.outer(d, d)
        G, Jg = (ufl.Identity(3) + (lam - 1) * dd) * G, Jg / lam
        a0, b0 = (None if v is None else (ufl.Identity(3) + (1 / lam - 1) * dd) * v
                  for v in (a0, b0))
    Fe = F * G
    Je = ufl.det(Fe)
    C = Fe.T * Fe
    I1 = ufl.tr(C)
    zero = ufl.as_vector([0.0, 0.0, 0.0])
    a = zero if a0 is None else _grown(Fg, a0)
    b = zero if b0 is None else _grown(Fg, b0)
    W = energy_function(law.expression, law.params)(
        I1, (I1**2 - ufl.tr(C * C)) / 2, Je, ufl.dot(a, C * a), ufl.dot(b, C * b),
        ufl.dot(a, C * b), list(law.values))
    P = ufl.diff(Jg * W, F)
    J = ufl.det(F)
    return dict(F=F, J=J, Je=Je, Jg=Jg, P=P, sigma=P * F.T / J)


class GrowthMechanics:
    """Growth-driven finite-strain equilibrium on a tetrahedral mesh (DOLFINx).

    points[nv,3] (mm), tets[ne,4] vertex ids, boundary_facets {name: int[nf,3] vertex ids}, all
    in the caller's numbering and complete on every rank (rank 0's copy builds the mesh).
    growth "line" | "area" | "volume" | "transverse" along unit `direction` (a vector or a
    `netdsl.mechanics.directions.DirectionField` of the reference coordinates); c1, K in MPa
    for the default neo-Hookean, or `law` (`netdsl.mechanics.laws.Law`) with `fibres` (a0, b0
    DirectionFields) for its fibre invariants, `prestretch` (λ, d: a vector or DirectionField)
    a natural state stretched by λ along d into the reference (`kinematics`). rollers
    {facet set: component} sets that displacement component to 0; `fixed` facet sets have u = 0;
    `pressure_surface` carries a follower pressure p J F⁻ᵀN (p > 0 pushes against the outward
    normal, e.g. a tube's inner wall outward). reuse_factorization, refactor_ratio, rtol, itol,
    max_iterations, max_line_search: Newton as in `netdsl.mechanics.newton` (`newton_options` may be
    replaced between solves); atol (N) defaults to 1e-12·2c1·extent². quadrature_degree of the
    volume integrals: 2 (default), the 4-point rule of the scikit-fem backend, so both assemble
    the same sums; the pressure uses a degree-4 triangle rule as there. linear_solver:
    "pardiso" (the default in one process when MKL is installed) or "mumps" (the default, and
    the only choice, under MPI). Under MPI every method is collective: call it on all ranks of
    `comm`.
    """

    def __init__(self, points, tets, boundary_facets, growth="line", direction=(0, 0, 1),
                 c1=1.6667, K=1.0, rollers=None, fixed=(), pressure_surface=None, *,
                 quadrature_degree=2, reuse_factorization=True, refactor_ratio=0.1,
                 rtol=1e-10, itol=1e-9, atol=None, max_iterations=30, max_line_search=8,
                 element_order=2, comm=MPI.COMM_WORLD, law=None, fibres=None,
                 prestretch=None, predictor=True, krylov=0, krylov_rtol=1e-6,
                 linear_solver=None):
        points = np.asarray(points, np.float64)
        self.comm, self.nv = comm, len(points)
        self.mesh = mesh = compat.create_tet_mesh(comm, points, tets)
        self.vmap = vmap = VertexMap(mesh, self.nv)
        x = ufl.SpatialCoordinate(mesh)
        if callable(direction):
            self.n = direction.ufl_vector(x)
        else:
            n = np.asarray(direction, np.float64)
            self.n = dolfinx.fem.Constant(mesh, PETSc.ScalarType(n / np.linalg.norm(n)))
        fa, fb = fibres if fibres is not None else (None, None)
        fa = fa.ufl_vector(x) if fa is not None else None
        fb = fb.ufl_vector(x) if fb is not None else None
        self.p = dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.0))
        if element_order not in (1, 2):
            raise ValueError(f"element order must be 1 or 2, got {element_order!r}")
        self.V = compat.function_space(mesh, element_order, (3,))
        self.V1 = compat.function_space(mesh, 1)
        self.u = dolfinx.fem.Function(self.V)
        self.theta = dolfinx.fem.Function(self.V1)
        self.theta.x.array[:] = 1.0
        self._u_converged = self.u.x.array.copy()
        self._theta_converged = self.theta.x.array.copy()
        self._pressure_converged = 0.0
        self._theta_input = np.ones(self.nv)
        self.predictor = predictor
        # (theta, pressure, u local arrays, theta input) of the last converged states before
        # the current one, oldest first (at most 2)
        self._history = []
        self._factor_stats = {}
        self._quadrature_degree = quadrature_degree
        dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree})
        if prestretch is not None:
            lam, d = prestretch
            d = (d.ufl_vector(x) if callable(d) else
                 ufl.as_vector([float(c) for c in np.asarray(d, float) / np.linalg.norm(d)]))
            prestretch = (float(lam), d)
        k = kinematics(self.u, self.theta, self.n, growth, float(c1), float(K), law, fa, fb,
                       prestretch)
        if law is not None and "c1" in law.params:
            c1 = law.parameter("c1")
        v = ufl.TestFunction(self.V)
        R = ufl.inner(k["P"], ufl.grad(v)) * dx
        self.has_pressure = pressure_surface is not None
        if self.has_pressure:
            facets = vmap.facets(boundary_facets[pressure_surface], owned_only=True)
            tags = dolfinx.mesh.meshtags(mesh, 2, facets, np.full(len(facets), 1, np.int32))
            ds = ufl.Measure("ds", domain=mesh, subdomain_data=tags,
                             metadata={"quadrature_degree": 4})   # scikit-fem's rule
            N = ufl.FacetNormal(mesh)
            R += self.p * k["J"] * ufl.inner(ufl.inv(k["F"]).T * N, v) * ds(1)
        dR = ufl.derivative(R, self.u, ufl.TrialFunction(self.V))
        self.bcs = self._dirichlet(boundary_facets, rollers or {}, fixed)
        self._residual_form, self._tangent_form = dolfinx.fem.form(R), dolfinx.fem.form(dR)
        self._A = dolfinx.fem.petsc.create_matrix(self._tangent_form)
        self._ksp = PETSc.KSP().create(comm)
        self._ksp.setOperators(self._A)
        compat.configure_direct(self._ksp, f"netdsl_mechanics_{next(_instances)}_",
                                symmetric=not self.has_pressure, krylov=krylov,
                                rtol=krylov_rtol)
        # one process: MKL PARDISO in single precision on the tangent's symmetric part, as in
        # the scikit-fem backend (MUMPS refactors the graft reference tangent in 1.2 s against
        # 0.41 s, back-substitutes in 0.042 s against 0.0098 s); under MPI, MUMPS
        if linear_solver is None:
            linear_solver = "pardiso" if comm.size == 1 and pardiso.available() else "mumps"
        if linear_solver not in ("pardiso", "mumps") or (linear_solver == "pardiso"
                                                         and comm.size > 1):
            raise ValueError(f"linear_solver {linear_solver!r}: 'mumps', or 'pardiso' in one "
                             "process")
        self._pardiso = PardisoSolver(symmetric=True) if linear_solver == "pardiso" else None
        self.factored = False
        extent = np.ptp(points, axis=0).max()
        atol = 1e-12 * 2 * float(c1) * extent**2 if atol is None else atol
        self.newton_options = NewtonOptions(rtol=rtol, itol=itol, atol=atol,
                                            max_iterations=max_iterations,
                                            max_line_search=max_line_search,
                                            reuse=reuse_factorization,
                                            refactor_ratio=refactor_ratio,
                                            krylov=krylov, krylov_rtol=krylov_rtol)
        self._setup_output(k, dx)

    def _dirichlet(self, boundary_facets, rollers, fixed):
        bcs = []
        for name, comp in rollers.items():
            Vi = self.V.sub(int(comp))
            dofs = dolfinx.fem.locate_dofs_topological(
                Vi, 2, self.vmap.facets(boundary_facets[name]))
            bcs.append(dolfinx.fem.dirichletbc(PETSc.ScalarType(0.0), dofs, Vi))
        for name in fixed:
            dofs = dolfinx.fem.locate_dofs_topological(
                self.V, 2, self.vmap.facets(boundary_facets[name]))
            bcs.append(dolfinx.fem.dirichletbc(np.zeros(3, PETSc.ScalarType), dofs, self.V))
        return bcs

    def _setup_output(self, k, dx):
        s = k["sigma"]
        q = ufl.as_vector([k["J"], k["Je"], k["Jg"], ufl.tr(s), s[0, 0], s[1, 1], s[2, 2],
                           s[1, 2], s[0, 2], s[0, 1]])
        self.Q = compat.function_space(self.mesh, 1, (10,))
        w = ufl.TestFunction(self.Q)
        self._project = dolfinx.fem.form(ufl.inner(q, w) * dx)
        self._lumped = self._assemble_owned(
            dolfinx.fem.form(ufl.inner(ufl.as_vector([1.0] * 10), w) * dx))
        self._volume = dolfinx.fem.form(k["J"] * dx)
        self.U1 = compat.function_space(self.mesh, 1, (3,))
        self._u1 = dolfinx.fem.Function(self.U1)
        self._extremes_expr = None
        self._extremes_ufl = ufl.as_vector([k["J"], k["Jg"], self.theta, ufl.tr(s)])

    @staticmethod
    def _assemble_owned(form) -> np.ndarray:
        b = dolfinx.fem.petsc.assemble_vector(form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return b.array.copy()

    # -- Newton -----------------------------------------------------------------------------
    def solve(self, theta_vertices, pressure: float = 0.0, revision: bool = False
              ) -> SolveInfo:
        """Equilibrium for vertex θ[nv] and pressure (MPa), Newton from the current state
        (times in the SolveInfo are this rank's); `revision`: it re-solves the step that gave
        the current state (`MechanicsSolver`). Raises SolverError, with u and θ
        restored to the last converged state, on θ ≤ 0, non-convergence or a failed line
        search.
        """
        theta = np.asarray(theta_vertices, np.float64)
        if theta.shape != (self.nv,):
            raise ValueError(f"theta has shape {theta.shape}, expected ({self.nv},)")
        if not np.all(np.isfinite(theta)) or theta.min() <= 0.0:
            raise SolverError(f"growth stretch theta must be finite and > 0 (min {theta.min():g})")
        if pressure != 0.0 and not self.has_pressure:
            raise ValueError("a pressure needs a pressure_surface")
        self.theta.x.array[:] = self.vmap.to_local(self.V1, theta)
        self.p.value = pressure
        try:
            options = self._predict(float(pressure)) if self.predictor else self.newton_options
            with _NewtonSystem(self) as system:
                info = newton(system, options)
        except SolverError:
            self._restore()
            raise
        self._history = advance_history(
            self._history, (self._theta_converged, self._pressure_converged, self._u_converged,
                            self._theta_input), (self.theta.x.array, pressure), revision)
        self._u_converged = self.u.x.array.copy()
        self._theta_converged = self.theta.x.array.copy()
        self._pressure_converged = pressure
        self._theta_input = theta.copy()
        return replace(info, time_assembly=system.time_assembly, time_solve=system.time_solve)

    def _dot(self, a: np.ndarray, b: np.ndarray) -> float:
        """The global inner product of two local θ arrays (owned entries; collective)."""
        n = self.V1.dofmap.index_map.size_local
        return self.comm.allreduce(float(a[:n] @ b[:n]), op=MPI.SUM)

    def _predict(self, pressure: float) -> NewtonOptions:
        """Start Newton from u extrapolated from the last converged states
        (`netdsl.mechanics.predictor.path_weights`: along the growth path at this pressure, or
        along the load path at this θ during the pressure ramp; quadratic from three, else
        linear from two): the first of them that is admissible, else the current state u₁,
        whose residual is not assembled; the residual tolerance is rtol·‖R‖ at the start
        (the scikit-fem backend's rule). Collective."""
        options = self.newton_options
        states = [(h[0], h[1], h[2]) for h in self._history] + [
            (self._theta_converged, self._pressure_converged, self._u_converged)]
        first, trials = path_weights([st[:2] for st in states], self.theta.x.array, pressure,
                                     dot=self._dot)
        states = [(st[0], st[2]) for st in states[first:]]
        u1 = self.u.x.array.copy()
        for w in trials:
            self.u.x.array[:] = sum(wk * st[1] for wk, st in zip(w, states))
            self.u.x.scatter_forward()
            with _NewtonSystem(self) as system:
                start = system.residual_norm(0.0)
            if np.isfinite(start):
                return replace(options, atol=max(options.atol, options.rtol * start))
            self.u.x.array[:] = u1
            self.u.x.scatter_forward()
        return options

    def _restore(self):
        self.u.x.array[:] = self._u_converged
        self.theta.x.array[:] = self._theta_converged
        self.p.value = self._pressure_converged
        self.u.x.scatter_forward()

    # -- checkpoints ------------------------------------------------------------------------
    def state(self) -> dict:
        """The converged state as arrays independent of dolfinx's numbering and of the number
        of ranks: "u_keys" [N] (`VertexMap.dof_keys`, sorted), "u" [N,3] dof values (mm),
        "theta" [nv], "pressure" [1] (MPa)."""
        n_owned = self.V.dofmap.index_map.size_local
        keys = self.vmap.dof_keys(self.V)[:n_owned]
        keys = np.concatenate(self.comm.allgather(keys))
        order = np.argsort(keys)

        def gathered(u):
            return np.concatenate(self.comm.allgather(u.reshape(-1, 3)[:n_owned]))[order]

        state = {"u_keys": keys[order], "u": gathered(self._u_converged),
                 "theta": self._theta_input.copy(),
                 "pressure": np.array([self._pressure_converged])}
        for k, (_, pressure, u, theta_input) in enumerate(reversed(self._history)):
            key = "previous" if k == 0 else "previous2"      # the predictor's earlier states
            state.update({f"{key}_u": gathered(u), f"{key}_theta": theta_input.copy(),
                          f"{key}_pressure": np.array([pressure])})
        return state

    def restore(self, state: dict) -> None:
        """Continue from a `state()` (possibly saved with another number of ranks)."""
        keys = self.vmap.dof_keys(self.V)
        pos = np.searchsorted(state["u_keys"], keys).clip(0, len(state["u_keys"]) - 1)
        if not np.array_equal(state["u_keys"][pos], keys):
            raise ValueError("the saved state belongs to another mesh")
        self.u.x.array[:] = np.asarray(state["u"], np.float64)[pos].ravel()
        self._theta_input = np.asarray(state["theta"], np.float64).copy()
        self.theta.x.array[:] = self.vmap.to_local(self.V1, self._theta_input)
        self._pressure_converged = float(state["pressure"][0])
        self.p.value = self._pressure_converged
        self._u_converged = self.u.x.array.copy()
        self._theta_converged = self.theta.x.array.copy()
        self.factored = False
        self._history = []
        for key in ("previous2", "previous"):
            if f"{key}_u" in state:
                theta_input = np.asarray(state[f"{key}_theta"], np.float64).copy()
                self._history.append((self.vmap.to_local(self.V1, theta_input),
                                      float(state[f"{key}_pressure"][0]),
                                      np.asarray(state[f"{key}_u"], np.float64)[pos].ravel(),
                                      theta_input))

    # -- output -----------------------------------------------------------------------------
    def vertex_fields(self, names=None) -> dict:
        """Vertex fields in input order on every rank: "u"[nv,3] (mm, nodal values) and, by
        lumped-mass L2 projection onto P1 (∫fφᵢ / ∫φᵢ), "J", "Je", "Jg", "tr_sigma" [nv] and
        "sigma" [nv,6] (MPa; Voigt order xx, yy, zz, yz, xz, xy). All of them whatever `names`
        asks for (one projection form)."""
        q = self.vmap.to_input(self.Q, self._assemble_owned(self._project) / self._lumped)
        self._u1.interpolate(self.u)
        n_owned = self.U1.dofmap.index_map.size_local
        u = self.vmap.to_input(self.U1, self._u1.x.array[:3 * n_owned])
        return {"u": u, "J": q[:, 0], "Je": q[:, 1], "Jg": q[:, 2], "tr_sigma": q[:, 3],
                "sigma": q[:, 4:]}

    def extremes(self) -> dict:
        """Extremes (min, max) of the discrete solution on all ranks: "J" = det F, "Jg",
        "theta", "tr_sigma" (MPa), the UFL expressions evaluated in every owned cell at the
        reference cell's vertices and at the points of the residual's quadrature rule
        (`MechanicsSolver.extremes`)."""
        if self._extremes_expr is None:
            import basix
            cell = basix.CellType.tetrahedron
            X, _ = basix.make_quadrature(cell, self._quadrature_degree)
            points = np.vstack([basix.geometry(cell), X])
            self._extremes_expr = dolfinx.fem.Expression(self._extremes_ufl, points)
        cells = np.arange(self.mesh.topology.index_map(3).size_local, dtype=np.int32)
        values = self._extremes_expr.eval(cells).reshape(len(cells), -1, 4).reshape(-1, 4)
        lo = values.min(axis=0) if len(values) else np.full(4, np.inf)
        hi = values.max(axis=0) if len(values) else np.full(4, -np.inf)
        lo, hi = np.ascontiguousarray(lo, np.float64), np.ascontiguousarray(hi, np.float64)
        self.comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
        self.comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
        return {name: (float(lo[i]), float(hi[i]))
                for i, name in enumerate(("J", "Jg", "theta", "tr_sigma"))}

    def volume(self) -> float:
        """Deformed volume ∫ det F dX (mm³)."""
        local = dolfinx.fem.assemble_scalar(self._volume)
        return float(self.comm.allreduce(local, op=MPI.SUM))


class _NewtonSystem:
    """`netdsl.mechanics.newton.NewtonSystem` over a GrowthMechanics' PETSc state (one solve; collective).

    The residual is assembled with zero rows at the Dirichlet dofs (u satisfies the homogeneous
    conditions throughout), the tangent with identity rows and columns there.
    """

    def __init__(self, mech: GrowthMechanics):
        self.mech = mech
        self.factor_stats = mech._factor_stats     # kept across solves (newton's cost rule)
        self.x = compat.petsc_vector(mech.u)
        self.x0 = self.x.copy()
        self.du = self.x.duplicate()
        self.du.set(0.0)
        self.b = dolfinx.fem.petsc.create_vector(mech._residual_form)
        self.b_trial = self.b.duplicate()
        self.time_assembly = self.time_solve = 0.0
        self.krylov_iterations = 0
        self._started = False

    def __enter__(self) -> "_NewtonSystem":
        return self

    def __exit__(self, *exc) -> None:
        """Free the PETSc vectors of this solve now (left to the garbage collector, about
        10 vectors' worth of memory per solve was never returned: 3.5 MB per solve on the
        graft reference mesh)."""
        for vec in (self.x0, self.du, self.b, self.b_trial):
            vec.destroy()

    @property
    def factored(self) -> bool:
        return self.mech.factored

    @factored.setter
    def factored(self, value: bool) -> None:
        self.mech.factored = value

    def _set_u(self, alpha: float) -> None:
        self.x.waxpy(alpha, self.du, self.x0)
        self.mech.u.x.scatter_forward()

    def residual_norm(self, alpha: float) -> float:
        t0 = time.perf_counter()
        self._set_u(alpha)
        b = self.b_trial
        with b.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, self.mech._residual_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(b, self.mech.bcs)
        self.time_assembly += time.perf_counter() - t0
        if not self._started:                      # the first residual is R(u) itself
            self.b, self.b_trial, self._started = b, self.b, True
        res = b.norm()
        return res if np.isfinite(res) else np.inf

    def direction(self, kind: str) -> float | None:
        """`NewtonSystem.direction`: the KSP is GMRES right-preconditioned by the MUMPS
        factorization, which PETSc keeps (``setReusePreconditioner``) unless `kind` is FRESH;
        a KEPT direction is one application of that factor to −R. In one process the factor
        is PARDISO's instead (`_pardiso_direction`)."""
        mech = self.mech
        self._set_u(0.0)
        if kind != KEPT:
            t0 = time.perf_counter()
            mech._A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(mech._A, mech._tangent_form, bcs=mech.bcs)
            mech._A.assemble()
            self.time_assembly += time.perf_counter() - t0
        if mech._pardiso is not None:
            return self._pardiso_direction(kind)
        t0 = time.perf_counter()
        pc = mech._ksp.getPC()
        pc.setReusePreconditioner(kind != FRESH)
        if kind == KEPT:
            pc.apply(self.b, self.du)
            reason = 1
        else:
            mech._ksp.solve(self.b, self.du)
            reason = mech._ksp.getConvergedReason()
            self.krylov_iterations = mech._ksp.getIterationNumber()
        self.time_solve += time.perf_counter() - t0
        if reason < 0:
            if kind == KRYLOV and reason == PETSc.KSP.ConvergedReason.DIVERGED_MAX_IT:
                return None                                  # kept factor too stale
            mech.factored = False
            raise SolverError(f"the MUMPS-preconditioned solve of the tangent failed (KSP "
                              f"reason {reason})")
        if kind == FRESH:
            mech.factored = True
        self.du.scale(-1.0)
        return self.du.norm()

    def _pardiso_direction(self, kind: str) -> float | None:
        """The direction with the PARDISO factor (one process): FRESH factors the assembled
        tangent, KRYLOV runs FGMRES (`netdsl.mechanics.krylov`) on it preconditioned by the
        kept factor, KEPT applies the factor; None when FGMRES needs more than its budget."""
        mech, solver = self.mech, self.mech._pardiso
        t0 = time.perf_counter()
        R = self.b.array
        K = None
        if kind != KEPT:
            indptr, indices, data = mech._A.getValuesCSR()
            K = sps.csr_matrix((data, indices, indptr), shape=mech._A.getSize())
        du, self.krylov_iterations, ok = factor_direction(
            kind, K, R, solver, mech.newton_options.krylov_rtol, mech.newton_options.krylov)
        self.time_solve += time.perf_counter() - t0
        if not ok:
            return None
        if kind == FRESH:
            mech.factored = True
        self.du.array[:] = du
        return self.du.norm()

    def accept(self, alpha: float) -> float:
        self.x.copy(self.x0)
        self.b, self.b_trial = self.b_trial, self.b
        return self.x.norm()
