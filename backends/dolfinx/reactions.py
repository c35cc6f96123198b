"""Backward-Euler reaction step assembled by DOLFINx from the network printed into UFL.

The species are a P1 vector Function c (block size ns). With the vertex quadrature rule the
weak backward-Euler residual

    R(c; v) = ∫ (c − c_old − dt f(c, x, p)) · v dx

decouples into one block per vertex, R_i = m_i (c_i − c_old,i − dt f(c_i, x_i, p)) with the
lumped mass m_i; the tangent blocks m_i (I − dt J_i) are assembled the same way, as a vector
form on a P1 space with ns² components. f and J are the sympy rates and Jacobian printed into
UFL (`netdsl.codegen.ufl_printer`); inputs x (X, Y, Z, t, J, tr σ, θ and prescribed columns) are a
P1 vector Function, parameters a vector Constant, so a form is compiled once per network.

Each vertex is solved by damped projected Newton with the rules of
``netdsl.chemistry.damping`` (those of the point stepper's ``be_step``: projection onto c ≥ 0,
halving on the weighted residual, bounded full steps, converged when a full update is below
atol + rtol |c|), vectorised over the vertices: every residual evaluation is one vector
assembly, and so is the tangent, whose ns × ns blocks are the entries of a P1 function with ns²
components (no sparse matrix); numpy solves the blocks. Under MPI every rank solves its owned
vertices and the loop decisions are collective. Units: c in concentration, dt in year.
"""

from __future__ import annotations

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from netdsl.chemistry.damping import (MAX_HALVINGS, accept, converged, project_points,
                                      take_full_step)
from netdsl.codegen.derive import derive
from netdsl.codegen.ufl_printer import load_ufl
from netdsl.errors import SolverError

from . import compat
from .vertices import VertexMap


class Reactions:
    """Reaction operator of an OdeSystem on points[nv, 3] (mm), tets[ne, 4].

    Arrays in and out are complete and in input vertex order on every rank; `step` is
    collective under MPI.
    """

    def __init__(self, points, tets, system, *, rtol: float = 1e-10, atol: float = 1e-12,
                 max_iter: int = 50, comm=MPI.COMM_WORLD):
        self.ns, self.nf = len(system.states), len(system.inputs)
        self.rtol, self.atol, self.max_iter = rtol, atol, max_iter
        self.comm, self.nv = comm, len(points)
        mesh = compat.create_tet_mesh(comm, np.asarray(points, np.float64), tets)
        self.vmap = VertexMap(mesh, self.nv)
        self.V = V = compat.function_space(mesh, 1, (self.ns,))
        self.c, self.c_old = dolfinx.fem.Function(V), dolfinx.fem.Function(V)
        self.X = compat.function_space(mesh, 1, (self.nf,)) if self.nf else None
        self.x = dolfinx.fem.Function(self.X) if self.nf else None
        self.p = dolfinx.fem.Constant(mesh, np.asarray(system.param_values, np.float64)
                                      if system.params else np.zeros(1))
        self.dt = dolfinx.fem.Constant(mesh, 0.0)
        rates, jacobian = load_ufl(system, derive(system))
        c = [self.c[k] for k in range(self.ns)]
        x = [self.x[j] for j in range(self.nf)]
        p = [self.p[k] for k in range(len(system.params))]
        f, J = rates(c, x, p), jacobian(c, x, p)
        ns = self.ns
        v = ufl.TestFunction(V)
        self.Q = Q = compat.function_space(mesh, 1, (ns * ns,))     # one ns x ns block per vertex
        q = ufl.TestFunction(Q)
        dx = ufl.Measure("dx", domain=mesh,
                         metadata={"quadrature_rule": "vertex", "quadrature_degree": 1})
        residual = sum((c[k] - self.c_old[k] - self.dt * f[k]) * v[k] for k in range(ns)) * dx
        block = [((1.0 if k == m else 0.0) - (self.dt * J[k][m] if J[k][m] is not None else 0.0))
                 * q[k * ns + m] for k in range(ns) for m in range(ns)
                 if k == m or J[k][m] is not None]
        self._R, self._K = dolfinx.fem.form(residual), dolfinx.fem.form(sum(block) * dx)
        self._b = dolfinx.fem.petsc.create_vector(self._R)
        self._bK = dolfinx.fem.petsc.create_vector(self._K)
        self.n_owned = V.dofmap.index_map.size_local
        self._ids = self.vmap.p1_input_ids(V)[:self.n_owned]
        q_pos = np.empty(self.nv, np.int64)
        q_pos[self.vmap.p1_input_ids(Q)[:self.n_owned]] = np.arange(self.n_owned)
        self._q_order = q_pos[self._ids]          # Q's owned block of each owned V vertex
        lumped = self._assemble(dolfinx.fem.form(sum(v[k] for k in range(ns)) * dx), ns)
        self.mass = lumped[:, :1]                                      # [n_owned, 1], mm³

    # ----- assembly ----------------------------------------------------------------------------
    def _assemble(self, form, width: int, vec=None) -> np.ndarray:
        """Owned entries [n_owned, width] of the assembled vector form (into vec if given)."""
        if vec is None:
            vec = dolfinx.fem.petsc.create_vector(form)
        with vec.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(vec, form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return vec.array[:self.n_owned * width].reshape(-1, width).copy()

    def _set_state(self, owned: np.ndarray) -> None:
        self.c.x.array[:self.n_owned * self.ns] = owned.ravel()
        self.c.x.scatter_forward()

    def _residual(self, owned: np.ndarray) -> np.ndarray:
        """Per-vertex residual c − c_old − dt f(c) [n_owned, ns] at the owned values."""
        self._set_state(owned)
        return self._assemble(self._R, self.ns, self._b) / self.mass

    def _blocks(self, owned: np.ndarray) -> np.ndarray:
        """I − dt J per vertex [n_owned, ns, ns] at the owned values."""
        self._set_state(owned)
        blocks = self._assemble(self._K, self.ns * self.ns, self._bK)[self._q_order]
        return blocks.reshape(-1, self.ns, self.ns) / self.mass[:, :, None]

    def _trial(self, x, d, lam, c_old, w):
        """(trial, weighted max update, weighted ‖residual‖², residual) of x + λ d projected
        (``damping.project_points``); x, d, c_old, trial, residual [n_owned, ns], lam [n_owned]."""
        trial, step = np.empty_like(x), np.empty(len(x))
        project_points(x, d, lam, c_old, self.rtol, self.atol, trial, step)
        r = self._residual(trial)
        return trial, step, np.sum((w * r) ** 2, axis=1), r

    def _all(self, flags: np.ndarray) -> bool:
        return bool(self.comm.allreduce(bool(np.all(flags)), op=MPI.LAND))

    # ----- the step ----------------------------------------------------------------------------
    def step(self, c, fields, p, dt: float) -> np.ndarray:
        """c_new [nv, ns] solving c_new = c + dt f(c_new, fields, p) at every vertex.

        c [nv, ns], fields [nv, nf] (prescribed columns filled), p [np], dt in year. Raises
        SolverError naming the first vertex (input numbering) whose Newton iteration failed.
        """
        c = np.asarray(c, np.float64).reshape(self.nv, self.ns)
        if len(p):
            self.p.value[:] = np.asarray(p, np.float64)
        self.dt.value = float(dt)
        if self.nf:
            self.x.x.array[:] = self.vmap.to_local(self.X, np.asarray(fields).reshape(self.nv, -1))
        self.c_old.x.array[:] = self.vmap.to_local(self.V, c)
        x, done = self._newton(c[self._ids])
        bad = ~done
        first = self.comm.allreduce(int(self._ids[bad].min()) if bad.any() else self.nv,
                                    op=MPI.MIN)
        if first < self.nv:
            raise SolverError(
                f"backward Euler Newton (UFL reactions) did not converge at vertex {first} "
                f"(dt = {dt:g} year, c = {c[first].tolist()}, fields = "
                f"{np.asarray(fields).reshape(self.nv, -1)[first].tolist()}) after "
                f"{self.max_iter} iterations")
        return self.vmap.to_input(self.V, x)

    def _newton(self, c_old: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Newton with a damped step at every owned vertex from c_old [n, ns] (the inputs
        set): (x [n, ns], converged [n])."""
        x = c_old.copy()
        w = 1.0 / (self.atol + self.rtol * np.abs(c_old))
        r = self._residual(x)
        g = np.sum((w * r) ** 2, axis=1)
        n = len(x)
        done, failed = np.zeros(n, bool), np.zeros(n, bool)
        full_steps = np.zeros(n, np.int64)
        for _ in range(self.max_iter):
            blocks = self._blocks(x)
            with np.errstate(all="ignore"):
                det = np.linalg.det(blocks)
            singular = ~(np.isfinite(det) & (det != 0.0))
            failed |= ~done & singular
            blocks[singular] = np.eye(self.ns)
            d = -np.linalg.solve(blocks, r[:, :, None])[:, :, 0]
            lam, decreased, (trial, step, gt, rt) = self._line_search(
                x, d, c_old, w, g, r, done | failed)
            full = ~(done | failed) & take_full_step(decreased, lam, full_steps)
            full_steps += full & decreased
            if not self._all(~full):
                lam[full] = 1.0
                t_, s_, g_, r_ = self._trial(x, d, lam, c_old, w)
                trial[full], step[full], gt[full], rt[full] = t_[full], s_[full], g_[full], r_[full]
            active = ~(done | failed)
            x[active], g[active], r[active] = trial[active], gt[active], rt[active]
            failed |= active & ~np.isfinite(g)
            done |= active & ~failed & converged(step <= 1.0, lam)
            if self._all(done | failed):
                break
        return x, done

    def _line_search(self, x, d, c_old, w, g, r, decreased):
        """Halve the step λ (at most MAX_HALVINGS times) at the vertices not yet `decreased`
        until `accept`: (λ [n], decreased [n], (trial x, scaled step, g, residual) there)."""
        lam = np.ones(len(x))
        decreased = decreased.copy()
        trial, step, gt, rt = x.copy(), np.zeros(len(x)), g.copy(), r.copy()
        for _half in range(MAX_HALVINGS + 1):
            t_, s_, g_, r_ = self._trial(x, d, lam, c_old, w)
            new = ~decreased & accept(s_ <= 1.0, g_, g, lam)
            trial[new], step[new], gt[new], rt[new] = t_[new], s_[new], g_[new], r_[new]
            decreased |= new
            if self._all(decreased):
                break
            lam[~decreased] *= 0.5
        return lam, decreased, (trial, step, gt, rt)
