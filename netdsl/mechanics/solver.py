"""The growth mechanics solver of every backend: Newton with factorization reuse on a backend's
discretization, the predictor, checkpoints, extremes and the output fields, written once.

A backend supplies a `Discretization` (assembly, linear solves, projection to the vertices,
reductions over MPI ranks) and subclasses `GrowthMechanics` with a constructor that builds it.
Arrays u are the backend's displacement dofs on this rank; θ is given at the mesh vertices
(the same [nv] array on every rank). Units: mm, MPa, N.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from netdsl.backend import SolveInfo
from netdsl.errors import SolverError
from netdsl.mechanics.kinematics import Kinematics, make_kinematics
from netdsl.mechanics.newton import EXACT, FRESH, KRYLOV, NewtonOptions, newton
from netdsl.mechanics.predictor import advance_history, path_weights

# The quadrature columns a discretization projects to the vertices, in this order ("sigma":
# the six Cauchy stress components in Voigt order, MPa); `voigt` gives those six.
COLUMNS = ("J", "Je", "Jg", "tr_sigma", "sigma")
VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
# The columns of `Discretization.point_values`, reported by `GrowthMechanics.extremes`.
EXTREMES = ("J", "Jg", "theta", "tr_sigma")


def voigt(sigma: np.ndarray) -> np.ndarray:
    """[..., 6] Voigt components (xx, yy, zz, yz, xz, xy) of symmetric tensors [..., 3, 3]."""
    return np.stack([sigma[..., i, j] for i, j in VOIGT], axis=-1)


def split_columns(q: np.ndarray) -> dict:
    """Vertex fields {"J", "Je", "Jg", "tr_sigma": [nv], "sigma": [nv,6]} from q [nv,10] in
    the order of COLUMNS."""
    return {"J": q[:, 0], "Je": q[:, 1], "Jg": q[:, 2], "tr_sigma": q[:, 3], "sigma": q[:, 4:]}


@dataclass(frozen=True)
class Setup:
    """What both backends' GrowthMechanics take besides the mesh and the boundary conditions."""

    kinematics: Kinematics
    newton: NewtonOptions
    predictor: bool = True          # extrapolate Newton's start along the path (`predict`)
    element_order: int = 2          # displacement: 2 (P2) or 1 (P1)
    quadrature_degree: int = 2      # 2: the 4-point rule (exact for the small-strain P2 stiffness)
    formulation: str = "displacement"   # or "mixed": the law's volumetric part at each
                                        # element's mean Je (docs/theory.md)


def setup(points, growth: str = "line", direction=(0, 0, 1), c1: float = 1.6667,
          K: float = 1.0, law=None, fibres=None, prestretch=None, predictor: bool = True,
          element_order: int = 2, quadrature_degree: int = 2, atol: float | None = None,
          reuse_factorization: bool = NewtonOptions.reuse, formulation: str = "displacement",
          **newton) -> Setup:
    """The `Setup` of a backend's GrowthMechanics keywords, with the defaults of both:
    kinematics by `make_kinematics` (c1, K in MPa for the default neo-Hookean), Newton by the
    fields of `netdsl.mechanics.newton.NewtonOptions` (`newton`: rtol, itol, max_iterations,
    max_line_search, refactor_ratio, krylov, krylov_rtol, ...; `reuse_factorization` is its
    `reuse`) with atol (N) 1e-12·modulus·L² by default (`Kinematics.modulus`, L the largest
    extent of points [nv,3], mm); `formulation` "displacement" or "mixed" (`Setup`)."""
    if element_order not in (1, 2):
        raise ValueError(f"element order must be 1 or 2, got {element_order!r}")
    if formulation not in ("displacement", "mixed"):
        raise ValueError(f"formulation must be 'displacement' or 'mixed', got {formulation!r}")
    kinematics = make_kinematics(growth, direction, c1, K, law, fibres, prestretch)
    if formulation == "mixed":
        _check_mixed(element_order, kinematics.law)
    if atol is None:
        atol = 1e-12 * kinematics.modulus() * np.ptp(np.asarray(points, float), axis=0).max()**2
    options = NewtonOptions(atol=atol, reuse=reuse_factorization, **newton)
    return Setup(kinematics, options, predictor, element_order, quadrature_degree, formulation)


def _check_mixed(element_order: int, law) -> None:
    """ValueError unless the mixed formulation applies: P2 and a law that takes it."""
    if element_order != 2:
        raise ValueError("the mixed formulation needs element_order = 2 (J is constant in a "
                         "linear tetrahedron, so its mean is no relief and P1 still locks)")
    problem = law.mixed_problem()
    if problem:
        raise ValueError(problem)


class Discretization(Protocol):
    """What a backend supplies to `GrowthMechanics`; u, R, Δu are its dof arrays on this rank.
    Under MPI every method is collective."""

    has_pressure: bool       # whether a follower pressure surface exists

    def zero(self) -> np.ndarray:
        """The displacement u = 0."""

    def set_loads(self, theta: np.ndarray, pressure: float) -> None:
        """Growth stretch θ [nv] at the vertices (checked finite and > 0) and pressure (MPa)."""

    def residual(self, u: np.ndarray) -> tuple[np.ndarray, bool]:
        """R(u) (N; zero on constrained dofs; a new array) and whether u is admissible
        (det F > 0 where the backend checks it)."""

    def tangent(self, u: np.ndarray, kind: str) -> Any:
        """The tangent at u for a direction of `kind` (`netdsl.mechanics.newton`), or None when
        that direction does not need it."""

    linear: Any              # its `netdsl.mechanics.linear.LinearSolver` (name, counts)

    def direction(self, kind: str, K, R: np.ndarray, options: NewtonOptions,
                  forcing: float | None = None) -> tuple[np.ndarray | None, int]:
        """(Δu = −K⁻¹R, Krylov iterations) by `kind`; Δu None when a KRYLOV direction needs
        more than options.krylov iterations; an iterative solver solves to the relative
        residual `forcing` (`netdsl.mechanics.linear`). Raises SolverError when the solve
        fails."""

    def norm(self, v: np.ndarray) -> float:
        """The global 2-norm of a dof array."""

    def save(self, u: np.ndarray) -> dict:
        """Checkpoint arrays of u, independent of ranks: {"u": ...} and any keys they need."""

    def load(self, state: dict, key: str) -> np.ndarray:
        """The dof array of the saved state[key] (arrays of `save`)."""

    def vertex_fields(self, u: np.ndarray, names) -> dict:
        """"u" [nv,3] and the COLUMNS projected to the vertices (at least `names` of them)."""

    def point_values(self, u: np.ndarray) -> np.ndarray:
        """[M,4] values of EXTREMES at this rank's points (each element's vertices and
        quadrature points)."""

    def reduce(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Elementwise min of lo and max of hi over the ranks."""

    def volume(self, u: np.ndarray) -> float:
        """Deformed volume ∫ det F dX (mm³)."""


class GrowthMechanics:
    """Quasi-static growth mechanics (`netdsl.backend.MechanicsSolver`) on a discretization.

    `newton_options` may be replaced between solves; `predictor` False starts Newton from the
    last converged state instead of an extrapolation (`predict`).
    """

    def __init__(self, discretization: Discretization, setup: Setup, nv: int):
        self.discretization = discretization
        self.newton_options, self.predictor = setup.newton, setup.predictor
        if discretization.linear.iterative:      # every direction an inexact Newton step
            self.newton_options = replace(setup.newton, reuse=False, inexact=True)
        self.u = discretization.zero()
        self.theta, self.pressure = np.ones(nv), 0.0
        self.factored = False           # a factorization of the tangent is kept for reuse
        self.factor_stats = {}          # kept across solves (newton's cost rule)
        self._u_converged = self.u.copy()
        self._history = []              # (theta, pressure, u) of the last converged states
                                        # before the current one, oldest first (at most 2)

    def set_loads(self, theta, pressure: float = 0.0) -> None:
        """Set θ [nv] and pressure (MPa) without solving."""
        theta = np.array(theta, float)
        if theta.shape != self.theta.shape:
            raise ValueError(f"theta has shape {theta.shape}, expected {self.theta.shape}")
        if not np.all(np.isfinite(theta)) or theta.min() <= 0.0:
            raise SolverError(f"growth stretch theta must be finite and > 0 (min {theta.min():g})")
        if pressure != 0.0 and not self.discretization.has_pressure:
            raise ValueError("a pressure needs a pressure_surface")
        self.discretization.set_loads(theta, float(pressure))
        self.theta, self.pressure = theta, float(pressure)

    def solve(self, theta, pressure: float = 0.0, revision: bool = False) -> SolveInfo:
        """Equilibrium for vertex θ[nv] and pressure (MPa), Newton from the current state (times
        in the SolveInfo are this rank's); `revision`: it re-solves the step that gave the
        current state (`netdsl.backend.MechanicsSolver`). Raises SolverError, with the last
        converged state restored, on θ ≤ 0, non-convergence, NaN or det F ≤ 0 in every
        line-search trial."""
        old = (self.theta.copy(), self.pressure)
        counts = self.discretization.linear.counts()
        try:
            self.set_loads(theta, pressure)
            options, start = (self.predict(old) if self.predictor
                              else (self.newton_options, None))
            system = NewtonIterate(self, options, start)
            info = newton(system, options)
        except SolverError:
            self.u = self._u_converged.copy()
            self.set_loads(*old)
            raise
        self._history = advance_history(self._history, (*old, self._u_converged),
                                        (self.theta, self.pressure), revision)
        self._u_converged = self.u.copy()
        krylov, setup = self.discretization.linear.since(counts)
        return replace(info, time_assembly=system.time_assembly, time_solve=system.time_solve,
                       krylov_iterations=krylov, time_setup=setup)

    def predict(self, current: tuple) -> tuple[NewtonOptions, tuple | None]:
        """Start Newton from u extrapolated from the last converged states and `current` (θ,
        pressure) (`netdsl.mechanics.predictor.path_weights`: along the growth path at this
        pressure, or along the load path at this θ during the pressure ramp; quadratic from
        three, else linear from two): the first of them that is admissible (det F > 0, a
        finite residual), else the current state u₁, whose residual is not assembled (the
        extrapolated start removes most of it: median 98 % in the two-way graft case 4).
        Returns the options with the residual tolerance rtol·‖R‖ at the start, and (R,
        admissible) there (None at u₁)."""
        disc, options = self.discretization, self.newton_options
        states = [*self._history, (*current, self.u)]
        first, trials = path_weights([st[:2] for st in states], self.theta, self.pressure)
        states = states[first:]
        for w in trials:
            trial = sum(wk * st[2] for wk, st in zip(w, states))
            R, admissible = disc.residual(trial)
            r = disc.norm(R)
            if admissible and np.isfinite(r):
                self.u = trial
                return replace(options, atol=max(options.atol, options.rtol * r)), (R, True)
        return options, None

    def state(self) -> dict:
        """The converged state as arrays independent of the number of ranks: the displacement
        (`Discretization.save`), vertex "theta" [nv], "pressure" [1] (MPa), and the
        predictor's earlier states ("previous_…", "previous2_…")."""
        disc = self.discretization
        state = {**disc.save(self._u_converged), "theta": self.theta.copy(),
                 "pressure": np.array([self.pressure])}
        for k, (theta, pressure, u) in enumerate(reversed(self._history)):
            key = "previous" if k == 0 else "previous2"
            state.update({f"{key}_theta": theta.copy(), f"{key}_pressure": np.array([pressure]),
                          f"{key}_u": disc.save(u)["u"]})
        return state

    def restore(self, state: dict) -> None:
        """Continue from a `state()`; the next Newton solve starts with a fresh factorization."""
        disc = self.discretization
        self.u = disc.load(state, "u")
        self._u_converged = self.u.copy()
        self.set_loads(np.asarray(state["theta"], float), float(state["pressure"][0]))
        self.factored = False
        self._history = [(np.asarray(state[f"{key}_theta"], float).copy(),
                          float(state[f"{key}_pressure"][0]), disc.load(state, f"{key}_u"))
                         for key in ("previous2", "previous") if f"{key}_u" in state]

    def vertex_fields(self, names=None) -> dict:
        """Vertex fields: "u" [nv,3] (mm, nodal values) and, by lumped-mass L2 projection onto
        P1 of the quadrature values, "J", "Je", "Jg", "tr_sigma" [nv] and "sigma" [nv,6] (MPa;
        Voigt order xx, yy, zz, yz, xz, xy); with `names`, at least those."""
        return self.discretization.vertex_fields(self.u, names)

    def extremes(self) -> dict:
        """(min, max) of "J" = det F, "Jg", "theta" and "tr_sigma" (MPa) of the discrete
        solution, evaluated in every element at its vertices and quadrature points from its
        own displacement gradient (no projection; the same on every rank)."""
        values = self.discretization.point_values(self.u)
        lo = values.min(axis=0) if len(values) else np.full(len(EXTREMES), np.inf)
        hi = values.max(axis=0) if len(values) else np.full(len(EXTREMES), -np.inf)
        lo, hi = self.discretization.reduce(np.ascontiguousarray(lo, np.float64),
                                            np.ascontiguousarray(hi, np.float64))
        return {name: (float(lo[i]), float(hi[i])) for i, name in enumerate(EXTREMES)}

    def volume(self) -> float:
        """Deformed volume ∫ det F dX (mm³)."""
        return self.discretization.volume(self.u)

    @property
    def linear(self):
        """The linear solver's `netdsl.mechanics.linear.LinearRecord` (name and counts)."""
        return self.discretization.linear


class NewtonIterate:
    """`netdsl.mechanics.newton.NewtonSystem` of one solve of a GrowthMechanics: it moves the
    mechanics' u; `start` is (R, admissible) already assembled at that u, or None."""

    def __init__(self, mech: GrowthMechanics, options: NewtonOptions, start=None):
        self.mech, self.options, self.disc = mech, options, mech.discretization
        self.du = None
        self.R = self.R_trial = None
        self.u_trial = mech.u
        self.time_assembly = self.time_solve = 0.0
        self.krylov_iterations = 0
        self.factor_stats = mech.factor_stats
        self._start = start
        self._K = None              # the tangent at u of a Krylov solve that ran out of budget
        self._fresh = None          # the tangent at u of the last FRESH direction (for EXACT)
        self._marked = None         # (u, R, Δu) of `mark`

    @property
    def factored(self) -> bool:
        return self.mech.factored

    @factored.setter
    def factored(self, value: bool) -> None:
        self.mech.factored = value

    def residual_norm(self, alpha: float) -> float:
        start, self._start = self._start, None
        self.u_trial = self.mech.u + alpha * self.du if alpha != 0.0 else self.mech.u
        if alpha == 0.0 and self.R is None and start is not None:
            R, admissible = start               # the predictor assembled it at this very u
        else:
            t0 = time.perf_counter()
            R, admissible = self.disc.residual(self.u_trial)
            self.time_assembly += time.perf_counter() - t0
        self.R_trial = R
        if self.R is None:
            self.R = R
        with np.errstate(over="ignore", invalid="ignore"):   # a trial far out: R huge or NaN
            res = self.disc.norm(R)
        return res if admissible and np.isfinite(res) else np.inf

    def direction(self, kind: str, forcing: float | None = None) -> float | None:
        """As `NewtonSystem.direction`; EXACT is the backend's KRYLOV direction on the tangent
        of the FRESH one just made, with options.refine iterations."""
        K, self._K = self._K, None      # u has not moved since that solve: the same tangent
        options = self.options
        if kind == EXACT:
            K, kind, options = self._fresh, KRYLOV, replace(options, krylov=options.refine)
        if K is None:
            t0 = time.perf_counter()
            K = self.disc.tangent(self.mech.u, kind)
            self.time_assembly += time.perf_counter() - t0
        self._fresh = K if kind == FRESH else self._fresh
        t0 = time.perf_counter()
        try:
            du, self.krylov_iterations = self.disc.direction(kind, K, self.R, options, forcing)
        except SolverError:
            self.mech.factored = False
            raise
        finally:
            self.time_solve += time.perf_counter() - t0
        if kind == FRESH:
            self.mech.factored = True
        if du is None:
            self._K = K
            return None
        self.du = du
        return self.disc.norm(du)

    def accept(self, alpha: float) -> float:
        self.mech.u = self.u_trial         # the array the last residual was assembled at
        self.R, self._fresh, self._K = self.R_trial, None, None
        return self.disc.norm(self.mech.u)

    def mark(self) -> float:
        self._marked = (self.mech.u, self.R, self.du)      # arrays are replaced, not changed
        return self.disc.norm(self.mech.u)

    def revert(self) -> None:
        self.mech.u, self.R, self.du = self._marked
        self._K = self._fresh = None
