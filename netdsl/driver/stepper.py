"""The growth stepper: the state of one scene run and its time steps (docs/theory.md §8).

Per time step (Lie splitting, all implicit in time):
1. inputs at the vertices: X, Y, Z, t, mechanical fields from the latest mechanics solve
   (staggered), prescribed species from their expressions;
2. reactions: one backward-Euler step of every solved species at every vertex (the backend's
   reaction operator if it has one, else netdsl's point stepper on the compiled kernels);
3. diffusion of the D > 0 species only: (M_L + dt D K) c1 = M_L c* (backend operator);
4. growth: theta from the change of the driving species (`netdsl.mechanics.growth`);
   theta <= 0 stops the run with the time and place;
5. mechanics: every step when two-way coupled (with optional fixed-point iterations of 1-4),
   otherwise only when the run manager asks (output times). A failed Newton solve is retried
   with the theta increment cut in halves, up to `plan.max_cuts` times.

With ``time.scheme = "trbdf2"`` (`plan.scheme`) each step of `plan.times` is instead covered
by one or more TR-BDF2 steps (`netdsl.chemistry.trbdf2`, second order, L-stable) of the vertex
chemistry with the trapezoidal θ update (`advance_theta` rule "trapezoidal", second order);
with ``time.rtol > 0`` the step size is controlled by the embedded error estimate on the
species and θ (the plan's times are then the output times; time.dt is the first step, every
plan time is hit exactly, by two even steps where the controller's step would leave a
sliver before it, rejected steps are retried smaller). The inputs at the stage times
are extrapolated, so the coupling does not lag at second order: θ linearly from the last two
states, the mechanical fields (two-way) through the last two or three mechanics states
(`_choose_order`). Two-way, tr σ and J of the stages also
respond at each vertex to the species that drives growth (`OdeSystem.with_local_response`, a
secant slope kept where it damps the loop), and with time.rtol > 0 the coupling's own error is
estimated after the mechanics solve, on every solved species; the step is repeated with the
mechanical fields interpolated to new end values while that estimate exceeds the tolerance (up
to `AUTO_CORRECTIONS` times) and coupling.iterations − 1 times in any case — the first repeat's
end values the freshly solved fields, relaxed by the loop gain the last twice-repeated step
measured (`_first_relaxation`), the later ones Anderson's iterate
(`netdsl.driver.acceleration`) — and rejected (retried smaller, from the mechanics state it
left) if the estimate still exceeds it (docs/theory.md §8.6).
The chemistry is netdsl's point kernels even when the backend has its own (backward Euler)
reaction operator.
Diffusing species are Strang-split around the step: half a step of diffusion (extrapolated
backward Euler, second order), the TR-BDF2 step, half a step of diffusion; with error control
the splitting's error is estimated by the swapped composition (`_swapped_strang`) and the larger
of it and the chemistry's estimate counts, per vertex and species.

Shapes: nv vertices, ns solved species, nf input columns (`OdeSystem.inputs`).
"""

from __future__ import annotations

import numpy as np

from netdsl.backend import VERTEX_FIELDS, Backend, SolveInfo
from netdsl.chemistry.stepper import step_points
from netdsl.chemistry.trbdf2 import GAMMA, Controller, error_norm, trbdf2_points
from netdsl.codegen import compile_system
from netdsl.driver.acceleration import Anderson
from netdsl.driver.timing import Timer
from netdsl.errors import SolverError
from netdsl.mechanics.growth import NOT_SECOND_ORDER
from netdsl.network.odesystem import COORDINATES
from netdsl.scene.plan import Plan

#: repeats of a two-way TR-BDF2 step (the first with the solved mechanical inputs, relaxed,
#: the later ones Anderson-accelerated) while the coupling's error estimate exceeds the tolerance
#: (time.rtol > 0), beyond coupling.iterations − 1
AUTO_CORRECTIONS = 3

#: mechanics states kept for the two-way TR-BDF2 inputs, extrapolated in time through the last
#: two (linear) or three (quadratic), whichever predicted the latest solve better
MECH_HISTORY = 3

#: secant pairs kept by the Anderson acceleration of a two-way step's repeats
ANDERSON_MEMORY = 3

#: the mechanical fields the network and the growth law can read (the rest only at outputs)
COUPLING_FIELDS = ("J", "tr_sigma")


class GrowthStepper:
    """State (c [nv, ns], theta [nv], mechanics) of one scene run and its time steps."""

    STATE = ("c", "theta", "theta_mech", "k_theta", "phi")

    def __init__(self, plan: Plan, backend: Backend, timer: Timer):
        self.plan, self.timer = plan, timer
        system, mesh = plan.system, plan.mesh
        with timer("compile"):
            self.compiled = compile_system(system)
        self.names = [s.name for s in system.states]
        self.p = np.asarray(system.param_values, dtype=np.float64)
        nv = mesh.num_vertices
        self.c = np.tile(np.asarray(system.initial, dtype=np.float64), (nv, 1))
        self.theta = np.ones(nv)
        self.theta_mech = np.ones(nv)          # theta of the last converged mechanics state
        self.k_theta = np.ones(nv)
        self.phi = np.zeros(nv)
        self.mech_fields: dict[str, np.ndarray] | None = None
        self.newton_total = 0
        self.steps_done = 0              # index into plan.times of the current state
        self.inputs = self._base_inputs()
        self.diffusion = None
        if plan.diffusing:
            D = np.array([system.diffusivity[self.names.index(n)] for n in plan.diffusing])
            with timer("setup"):
                self.diffusion = backend.diffusion(mesh, D)
            self.diff_cols = [self.names.index(n) for n in plan.diffusing]
        self.reactions = None
        if system.states:
            with timer("setup"):
                self.reactions = backend.reactions(mesh, system)
        self.mechanics = None
        if plan.mechanics is not None:
            with timer("setup"):
                self.mechanics = backend.mechanics(mesh, plan.mechanics)
        self.scheme = getattr(plan, "scheme", "euler")
        self.rtol = float(getattr(plan, "rtol", 0.0) or 0.0)
        self.control = None
        if self.scheme == "trbdf2":
            self._setup_trbdf2(backend)

    # ----- chemistry --------------------------------------------------------------------------
    def _base_inputs(self) -> np.ndarray:
        system, pts = self.plan.system, self.plan.mesh.points
        f = np.zeros((len(pts), len(system.inputs)))
        for j, s in enumerate(system.inputs):
            if s.name in COORDINATES:
                f[:, j] = pts[:, COORDINATES.index(s.name)]
            elif s.name in ("J", "theta"):
                f[:, j] = 1.0
        return f

    def update_inputs(self, t: float) -> None:
        """Fill the input columns inputs [nv, nf] for time t (year) from theta and the latest
        mechanics."""
        for j, s in enumerate(self.plan.system.inputs):
            name = s.name
            if name == "t":
                self.inputs[:, j] = t
            elif name == "theta":
                self.inputs[:, j] = self.theta
            elif name in COUPLING_FIELDS and self.mech_fields is not None:
                self.inputs[:, j] = self.mech_fields[name]
        if self.plan.prescribed:
            self.inputs = self.compiled.prescribe(self.inputs, self.p)

    def _chemistry(self, c0: np.ndarray, t1: float, dt: float) -> np.ndarray:
        with self.timer("chemistry"):
            self.update_inputs(t1)
            if self.reactions is not None:
                c1 = self.reactions.step(c0, self.inputs, self.p, dt)
            else:
                c1 = step_points(self.compiled, c0, self.inputs, self.p, dt)
        if self.diffusion is not None:
            with self.timer("diffusion"):
                c1[:, self.diff_cols] = self.diffusion.step(c1[:, self.diff_cols], dt)
        return c1

    def _grow(self, theta0: np.ndarray, c0: np.ndarray, c1: np.ndarray, t1: float,
              dt: float) -> np.ndarray:
        law = self.plan.growth
        if law is None:
            return theta0
        s = self.names.index(law.species)
        dc = c1[:, s] - c0[:, s]
        theta1 = law.advance(theta0, dc, dt=dt, c=c1[:, s], fields=self.mech_fields)
        self.k_theta = law.k(theta1)
        self.phi = law.gain * dc / dt
        bad = ~(theta1 > 0)
        if bad.any():
            i = int(np.argmax(bad))
            x = self.plan.mesh.points[i]
            raise SolverError(f"growth stretch theta = {theta1[i]:.4g} <= 0 at t = {t1:g} year, "
                              f"vertex {i} (X, Y, Z) = ({x[0]:.4g}, {x[1]:.4g}, {x[2]:.4g}): "
                              f"gain {law.gain:g} times the change of {law.species} shrank the "
                              "tissue to nothing (the growth law does not keep theta > 0)")
        return theta1

    # ----- mechanics --------------------------------------------------------------------------
    def solve_mechanics(self, t: float, all_fields: bool = False, revision: bool = False
                        ) -> None:
        """Equilibrium at the current theta; on failure cut the theta increment in halves.
        `mech_fields` then holds the coupling's fields "J" and "tr_sigma" (all of them with
        `all_fields`; `output_fields` completes them). `revision`: the solve re-solves the
        step of the last one with corrected theta (`MechanicsSolver.solve`)."""
        theta, pressure = self.theta, self.plan.pressure
        start, fraction, done = self.theta_mech, 1.0, 0.0
        cuts = 0
        with self.timer("mechanics"):
            while done < 1.0:
                target = min(1.0, done + fraction)
                trial = start + target * (theta - start)
                try:
                    info = self.mechanics.solve(trial, pressure, revision=revision and not done)
                except SolverError as err:
                    cuts += 1
                    if cuts > self.plan.max_cuts:
                        raise SolverError(f"mechanics did not converge at t = {t:g} year after "
                                          f"{self.plan.max_cuts} cuts of the growth increment: "
                                          f"{err}") from None
                    fraction /= 2
                    continue
                self._account(info)
                done = target
                self.theta_mech = trial
            self.mech_fields = self.mechanics.vertex_fields(None if all_fields
                                                            else COUPLING_FIELDS)

    def ramp_pressure(self) -> None:
        """Apply the pressure load in `plan.ramp_steps` equal increments at theta = 1."""
        n = self.plan.ramp_steps
        for i in range(1, n + 1):
            with self.timer("mechanics"):
                try:
                    info = self.mechanics.solve(self.theta_mech, self.plan.pressure * i / n)
                except SolverError as err:
                    raise SolverError(f"pressure ramp step {i}/{n} did not converge: {err}") \
                        from None
                self._account(info)

    def _account(self, info: SolveInfo) -> None:
        self.newton_total += info.iterations
        self.timer.seconds["mechanics: assembly"] += info.time_assembly
        self.timer.seconds["mechanics: solve"] += info.time_solve

    def start(self) -> None:
        """The state at t = 0: pressure ramp and the first equilibrium (when mechanics is on)."""
        if self.mechanics is not None:
            if self.plan.pressure:
                self.ramp_pressure()
            self.solve_mechanics(0.0)
            if self.control is not None:
                self._mech_record(0.0)
        self.update_inputs(0.0)

    # ----- time loop --------------------------------------------------------------------------
    def step(self, n: int) -> None:
        """Advance from times[n-1] to times[n].

        One-way, or two-way with one iteration: the plain stagger (chemistry with the stress of
        the previous step, then θ, then mechanics). Two-way with more iterations: a fixed point
        c = G(c) of chemistry ∘ stress(θ(c)) over the step, relaxed by Aitken's Δ² rule
        (ω in [0.01, 1], which keeps c ≥ 0) or plain Picard; converged when
        max|G(c) − c| ≤ tolerance·max|G(c)|.
        """
        self.steps_done = n
        if self.control is not None:
            self._step_trbdf2(n)
            return
        t1 = self.plan.times[n]
        dt = t1 - self.plan.times[n - 1]
        c0, theta0 = self.c, self.theta
        fp = self.plan.fixed_point
        iterations = fp.iterations if self.plan.coupling == "two-way" else 1
        tolerance, aitken = fp.tolerance, fp.relaxation == "aitken"
        c, r_old, omega, converged = None, None, 1.0, iterations == 1
        for k in range(iterations + 1):
            g = self._chemistry(c0, t1, dt)
            if c is None:
                c = g
            else:
                r = (g - c).ravel()
                change = np.max(np.abs(r)) / max(np.max(np.abs(g)), 1e-300)
                if change < tolerance:
                    c, converged = g, True
                elif k == iterations:
                    raise SolverError(
                        f"the two-way fixed-point iteration did not converge at t = {t1:g} "
                        f"year: relative change {change:.3g} after {iterations} iterations "
                        f"(coupling.tolerance {tolerance:g}); reduce time.dt or the stress "
                        "sensitivity")
                else:
                    if aitken and r_old is not None:
                        dr = r - r_old
                        omega = float(np.clip(-omega * (r_old @ dr) / max(dr @ dr, 1e-300),
                                              0.01, 1.0))
                    c, r_old = c + omega * (g - c), r
            self.theta = self._grow(theta0, c0, c, t1, dt)
            if self.plan.mechanics_every_step:
                self.solve_mechanics(t1, revision=k > 0)
            if converged:
                break
        self.c = c

    # ----- TR-BDF2 (time.scheme = "trbdf2") -----------------------------------------------------
    def _setup_trbdf2(self, backend: Backend) -> None:
        if self.reactions is not None and getattr(backend, "is_root", True):
            import sys
            print(f"time.scheme = 'trbdf2': the {getattr(backend, 'name', '?')} backend's "
                  "reaction operator is backward Euler only; using netdsl's point kernels on "
                  "the vertices instead", file=sys.stderr)
        if self.plan.growth is not None and not self.plan.growth.second_order:
            raise SolverError(NOT_SECOND_ORDER)
        self.reactions = None
        dt = float(self.plan.times[1] - self.plan.times[0])
        self.control = Controller(h_max=dt)
        if self.plan.first_step > 0:
            self.control.h = min(self.plan.first_step, dt)
        self.atol = 1e-3 * self.rtol if self.rtol > 0 else 0.0
        # history for the linear predictor of the inputs: (t, theta) before the current state,
        # and the last `MECH_HISTORY` mechanics solves (t, fields)
        self._theta_prev: tuple[float, np.ndarray] | None = None
        self._mech_hist: list[tuple[float, dict]] = []
        self._order = 2                  # mechanics states the inputs are extrapolated through
        # two-way: the stage's mechanical inputs respond to the local driving species
        self.local = None
        self._coupling = None        # (end-time input columns, ∂c/∂m) of the last trial
        self._loop_gain = None       # (G, h): the coupling loop's gain in the last step of h
        self._raw_gains = {}         # ∂c(t + h)/∂m with the slopes off, of the step's first trial
        law, system = self.plan.growth, self.plan.system
        if self.plan.coupling == "two-way" and law is not None:
            self.responding = tuple(s.name for s in system.inputs if s.name in COUPLING_FIELDS)
            if self.responding:
                with self.timer("compile"):
                    self.local = compile_system(
                        system.with_local_response(law.species, self.responding))

    def _mech_record(self, t: float) -> None:
        if self.mech_fields is not None:
            self._mech_hist = (self._mech_hist + [(t, self._coupling_state())])[-MECH_HISTORY:]

    def _coupling_state(self) -> dict[str, np.ndarray]:
        """Copies of the last mechanics solve's coupling fields and of the species that drives
        growth ("drive"), the state the two-way inputs are interpolated through."""
        state = {k: self.mech_fields[k].copy() for k in COUPLING_FIELDS}
        if self.plan.growth is not None:
            state["drive"] = self.c[:, self.names.index(self.plan.growth.species)].copy()
        return state

    def _mech_at(self, t: float, end: tuple[float, dict] | None) -> dict | None:
        """Mechanical input fields at time t: the Lagrange polynomial in time through the last
        `_order` mechanics states (with `end`, a corrector pass, ending with `end`), constant
        from one."""
        points = self._mech_hist + ([end] if end is not None else [])
        if not points:
            return self.mech_fields
        return _lagrange(points[-self._order:], t)

    def _choose_order(self, t1: float) -> None:
        """After the first mechanics solve of the step ending at t1: extrapolate the next steps'
        inputs through two states or three, whichever would have predicted this solve with the
        smaller coupling error (`_coupling_error`); linear extrapolation suits a field that
        turns or oscillates from step to step, quadratic a smooth one."""
        if len(self._mech_hist) < 3 or self._coupling is None:
            return
        errors = {n: self._coupling_error(_lagrange(self._mech_hist[-n:], t1)) for n in (2, 3)}
        self._order = min(errors, key=errors.get)

    def _inputs_at(self, t: float, theta: np.ndarray, mech: dict | None,
                   slopes: dict | None = None) -> np.ndarray:
        """The input columns [nv, nf] at time t for θ and the mechanical fields `mech`, with
        the local-response columns (`slopes`, then the driving species) when two-way."""
        saved = self.theta, self.mech_fields
        self.theta = theta
        if mech is not None:
            self.mech_fields = mech
        try:
            self.update_inputs(t)
            columns = self.inputs.copy()
        finally:
            self.theta, self.mech_fields = saved
        if self.local is None:
            return columns
        if mech is None or "drive" not in mech:
            return np.column_stack([columns] + [0.0 * columns[:, 0]] * (len(slopes) + 1))
        return np.column_stack([columns] + [slopes[m] for m in self.responding]
                               + [mech["drive"]])

    def _slopes(self) -> dict[str, np.ndarray]:
        """Per vertex, the response d m / d c_s of each mechanical input m to the driving
        species, estimated from the last two mechanics states (a secant, regularized where c_s
        hardly changed): m' = Δm Δc / (Δc² + ε²), ε the error scale of c_s."""
        nv = self.plan.mesh.num_vertices
        if len(self._mech_hist) < 2:
            return {m: np.zeros(nv) for m in self.responding}
        (_, f0), (_, f1) = self._mech_hist[-2:]
        dc = f1["drive"] - f0["drive"]
        eps = self.atol + self.rtol * np.maximum(np.abs(f0["drive"]), np.abs(f1["drive"]))
        w = dc / (dc * dc + eps * eps + 1e-300)
        return {m: (f1[m] - f0[m]) * w for m in self.responding}

    def _stage_inputs(self, times, t_now: float, end: tuple[float, dict] | None,
                      slopes: dict | None) -> list[np.ndarray]:
        """The input columns [nv, nf(+)] at each of `times` (the stages of a step from t_now):
        θ extrapolated, the mechanical fields through `_mech_at`, the kept slopes."""
        return [self._inputs_at(s, self._theta_at(s, t_now), self._mech_at(s, end), slopes)
                for s in times]

    def _theta_at(self, t: float, t_now: float) -> np.ndarray:
        if self._theta_prev is None:
            return self.theta
        tp, thp = self._theta_prev
        return self.theta + (t - t_now) * (self.theta - thp) / (t_now - tp)

    def _trbdf2_trial(self, t: float, h: float, end: tuple[float, dict] | None):
        """One TR-BDF2 step from the current state: (c1, theta1, err)."""
        times = (t, t + GAMMA * h, t + h)
        slopes = self._slopes() if self.local is not None else None
        fields = self._stage_inputs(times, t, end, slopes)
        c0 = self._diffuse(self.c, h / 2)
        with self.timer("chemistry"):
            if self.local is not None:
                fields = self._stabilizing(c0, fields, h, repeat=end is not None)
            c_g, c1, est = trbdf2_points(self.local or self.compiled, c0, *fields, self.p, h)
        c1 = self._diffuse(c1, h / 2)
        if self.diffusion is not None and self.rtol > 0:
            nf = self.compiled.nf
            used = None if self.local is None else {
                m: fields[-1][:, nf + k] for k, m in enumerate(self.responding)}
            split = c1 - self._swapped_strang(t, h, end, used)
            est = np.where(np.abs(split) > np.abs(est), split, est)
        law = self.plan.growth
        theta1 = self.theta
        err = error_norm(est, self.c, c1, self.rtol, self.atol) if self.rtol > 0 else 0.0
        if law is not None:
            s = self.names.index(law.species)
            dc = c1[:, s] - self.c[:, s]
            theta1 = law.advance(self.theta, dc, rule="trapezoidal")
            if self.rtol > 0:
                e_theta = np.abs(law.d_theta_dc(theta1) * est[:, s])
                err = max(err, float(np.max(e_theta / (self.atol + self.rtol * np.abs(theta1)))))
        return c1, theta1, err

    def _stabilizing(self, c0: np.ndarray, fields: list, h: float, repeat: bool = False
                     ) -> list:
        """The stage input columns with each slope m' kept only where the loop it closes is
        a negative feedback over the step: m' · ∂c_s(t + h)/∂m < 0, the derivative by a
        finite difference of the step with the slopes off (a positive feedback is no source
        of instability for the staggered inputs, and a secant slope of the wrong sign would
        make the stage solves nearly singular). Every species' sensitivity ∂c(t + h)/∂m
        [nv, ns], with the kept slope, is stored for `_coupling_error`. A `repeat` of the step
        (the same state, h and slopes; only the end inputs moved, by the coupling's error)
        keeps the derivatives of its first trial instead of differencing again."""
        nf = self.compiled.nf
        s = self.names.index(self.plan.growth.species)
        if not (repeat and self._raw_gains):
            off = [f.copy() for f in fields]
            for f in off:
                f[:, nf:nf + len(self.responding)] = 0.0
            base = trbdf2_points(self.local, c0, *off, self.p, h)[1]
            self._raw_gains = {}
        out, gains = [f.copy() for f in fields], {}
        for k, m in enumerate(self.responding):
            if m not in self._raw_gains:
                j = self.compiled.input_names.index(m)
                delta = 1e-6 * (1.0 + float(np.max(np.abs(off[-1][:, j]))))
                bumped = [f.copy() for f in off]
                for f in bumped:
                    f[:, j] += delta
                self._raw_gains[m] = (trbdf2_points(self.local, c0, *bumped, self.p, h)[1]
                                      - base) / delta
            gain = self._raw_gains[m]
            for f in out:
                f[:, nf + k] = np.where(f[:, nf + k] * gain[:, s] < 0.0, f[:, nf + k], 0.0)
            slope = out[-1][:, nf + k]
            # with the kept slope, the implicit loop through the driving species:
            # δc = gain δm / (1 − slope gain_s) for every species
            gains[m] = gain / (1.0 - slope * gain[:, s])[:, None]
        self._coupling = (out[-1], gains)
        return out

    def _diffuse(self, c: np.ndarray, tau: float) -> np.ndarray:
        """Diffusion of the D > 0 columns of c [nv, ns] over tau (year) by extrapolated
        backward Euler, 2·BE(tau/2)² − BE(tau) (second order, L-stable, conserves each
        species' total like BE itself; docs/theory.md §8.6); c unchanged without diffusing
        species. Strang splitting's half step is tau = h/2."""
        if self.diffusion is None:
            return c
        x = c[:, self.diff_cols]
        with self.timer("diffusion"):
            two = self.diffusion.step(self.diffusion.step(x, tau / 2), tau / 2)
            one = self.diffusion.step(x, tau)
        out = c.copy()
        out[:, self.diff_cols] = 2.0 * two - one
        return out

    def _swapped_strang(self, t: float, h: float, end: tuple[float, dict] | None,
                        slopes: dict | None) -> np.ndarray:
        """The step from the current state by the other Strang composition, chemistry over
        h/2, diffusion over h, chemistry over h/2 (TR-BDF2 half steps with the same inputs as
        the step: θ and the mechanical fields at their stage times, the slopes the step kept):
        c [nv, ns] at t + h. Both compositions are second order with different error
        constants, so their difference estimates the splitting error (O(h³))."""
        system, half = self.local or self.compiled, h / 2
        c = self.c
        for k, start in enumerate((t, t + half)):
            fields = self._stage_inputs((start, start + GAMMA * half, start + half), t, end,
                                        slopes)
            with self.timer("chemistry"):
                c = trbdf2_points(system, c, *fields, self.p, half)[1]
            if k == 0:
                c = self._diffuse(c, h)
        return c

    def _trbdf2_accept(self, t: float, h: float, c1: np.ndarray, theta1: np.ndarray) -> None:
        law = self.plan.growth
        if law is not None:
            s = self.names.index(law.species)
            dc = c1[:, s] - self.c[:, s]
            self.k_theta = law.k(theta1)
            self.phi = law.gain * dc / h
            bad = ~(theta1 > 0)
            if bad.any():
                i = int(np.argmax(bad))
                raise SolverError(f"growth stretch theta = {theta1[i]:.4g} <= 0 at t = "
                                  f"{t + h:g} year, vertex {i}")
        self._theta_prev = (t, self.theta)
        self.c, self.theta = c1, theta1

    def _step_trbdf2(self, n: int) -> None:
        t, t_end = float(self.plan.times[n - 1]), float(self.plan.times[n])
        ctl = self.control
        fp = self.plan.fixed_point
        iterations = fp.iterations if self.plan.coupling == "two-way" else 1
        h = ctl.first()
        retry = False                   # the last trial's mechanics state was rejected
        while t < t_end - 1e-12 * max(1.0, abs(t_end)):
            if t + 1.05 * h >= t_end:
                h = t_end - t
            elif self.rtol > 0 and t + 2.0 * h > t_end:
                h = 0.5 * (t_end - t)       # two even steps to the output, not h and a sliver
            try:
                c1, theta1, err = self._trbdf2_trial(t, h, None)
            except SolverError:
                if self.rtol <= 0:
                    raise
                c1, theta1, err = None, None, np.inf
            if self.rtol > 0 and not err <= 1.0:
                h = self._reject(h, err, t, "")
                continue
            state = (self.c, self.theta, self._theta_prev)
            self._trbdf2_accept(t, h, c1, theta1)
            if self.plan.mechanics_every_step:
                used = self._mech_at(t + h, None)         # the end inputs the step used
                self.solve_mechanics(t + h, revision=retry)   # a retry replaces that state
                retry = False
                coupling, passes, limit = self._coupling_error(), 0, iterations - 1
                self._choose_order(t + h)
                repeats = weights = None
                while passes < limit + (AUTO_CORRECTIONS if coupling > 1.0 else 0):
                    if repeats is None:
                        repeats = Anderson(ANDERSON_MEMORY, self._first_relaxation(h))
                        weights = self._coupling_weights()
                    used = self._end_inputs(repeats, used, weights)
                    try:
                        change, err_repeat = self._correct(t, h, state, used)
                    except SolverError:
                        if self.rtol <= 0:
                            raise
                        err = np.inf                # retried smaller, like a failed trial
                        break
                    err = max(err, err_repeat)
                    passes += 1
                    before, coupling = coupling, self._coupling_error()
                    if change < fp.tolerance or (passes >= limit and (
                            coupling <= 1.0 or (passes > 1 and coupling > before))):
                        break
                if repeats is not None and (gain := repeats.gain(weights)) is not None:
                    self._loop_gain = (gain, h)
                if self.rtol > 0 and not max(err, coupling) <= 1.0:
                    self.c, self.theta, self._theta_prev = state      # retried smaller
                    why = (" (the two-way coupling's error)" if coupling >= err else
                           " (a repeat of the step failed)" if err == np.inf else
                           " (the chemistry's error with the corrected stress)")
                    h = self._reject(h, max(err, coupling), t, why)
                    retry = True
                    continue
                self._mech_record(t + h)
                err = max(err, coupling)
            ctl.accept(h, err)
            t += h
            h = ctl.h

    def _first_relaxation(self, h: float) -> float:
        """ω of a step's first repeat: 1/(1 − G) for the loop gain G along its first residual
        measured in the last step that repeated twice (`Anderson.gain`), scaled to the step h
        (the gain grows with the step), within [0.05, 1]; 1 (the solved fields) before any."""
        if self._loop_gain is None:
            return 1.0
        gain, h_then = self._loop_gain
        scaled = gain * h / h_then
        return min(1.0, max(0.05, 1.0 / (1.0 - scaled))) if scaled < 1.0 else 1.0

    def _reject(self, h: float, err: float, t: float, why: str) -> float:
        """The step to retry after one of h (year) with error `err` > 1 from t; a SolverError
        when it falls below 1e-10 of the largest step."""
        h = self.control.reject(h, err)
        if h < 1e-10 * self.control.h_max:
            raise SolverError(f"TR-BDF2 step size fell below {h:.3g} year at t = {t:g}{why}")
        return h

    def _coupling_weights(self) -> np.ndarray:
        """Per vertex and coupling field (`COUPLING_FIELDS` order, concatenated [nf·nv]), the
        largest |∂c_i(t + h)/∂m| / (atol + rtol |c_i|) over the solved species i of the last
        trial (0 for a field no species responds to): a change of m there by 1/weight is one
        unit of the coupling's error (`_coupling_error`). Without that estimate (no error
        control or no local response), 1 / the field's largest magnitude."""
        nv = self.plan.mesh.num_vertices
        if self._coupling is None or self.rtol <= 0:
            return np.concatenate([np.full(nv, 1.0 / (np.max(np.abs(self.mech_fields[m]))
                                                      + 1e-300)) for m in COUPLING_FIELDS])
        _, gains = self._coupling
        scale = self.atol + self.rtol * np.abs(self.c)
        return np.concatenate([np.max(np.abs(gains[m]) / scale, axis=1) if m in gains
                               else np.zeros(nv) for m in COUPLING_FIELDS])

    def _end_inputs(self, repeats: Anderson, used: dict, weights: np.ndarray) -> dict:
        """The mechanical fields at the step's end for its next repeat: the Anderson iterate
        (`repeats`, `weights` of `_coupling_weights`) from the fields the last pass `used` and
        those it solved; the driving species as the last pass left it."""
        solved = self._coupling_state()
        x = repeats.next(np.concatenate([used[m] for m in COUPLING_FIELDS]),
                         np.concatenate([solved[m] for m in COUPLING_FIELDS]), weights)
        end = dict(zip(COUPLING_FIELDS, np.split(x, len(COUPLING_FIELDS))))
        if "drive" in solved:
            end["drive"] = solved["drive"]
        return end

    def _correct(self, t: float, h: float, state: tuple, end_fields: dict
                 ) -> tuple[float, float]:
        """Repeat the step from `state` (c, θ, θ history at t) with the mechanical inputs
        interpolated to `end_fields` at t + h, and solve the mechanics again; returns the
        relative change of θ and the repeat's own error estimate (species and θ, in the
        step's error norm: the repeat's solution is the one kept, so its estimate counts
        with the first trial's)."""
        end = (t + h, end_fields)
        old_theta = self.theta
        self.c, self.theta, self._theta_prev = state
        c1, theta1, err = self._trbdf2_trial(t, h, end)
        self._trbdf2_accept(t, h, c1, theta1)
        self.solve_mechanics(t + h, revision=True)
        return float(np.max(np.abs(theta1 - old_theta)) / np.max(np.abs(theta1))), err

    def _coupling_error(self, predicted: dict | None = None) -> float:
        """The coupling's share of the local error, in the units of the step's error norm:
        per vertex and solved species i, |∂c_i(t + h)/∂m · (m solved − m used at t + h)| /
        (atol + rtol |c_i|) for each mechanical input m (the change a repeat of the step with
        the solved inputs would make, to first order), the largest; 0 without error control or
        a mechanical input. With `predicted` (fields m and "drive"), for those inputs instead
        of the ones the step used."""
        if self.local is None or self.rtol <= 0 or self._coupling is None:
            return 0.0
        end, gains = self._coupling
        nf, s = self.compiled.nf, self.names.index(self.plan.growth.species)
        scale = self.atol + self.rtol * np.abs(self.c)
        worst = 0.0
        for k, m in enumerate(self.responding):
            j = self.compiled.input_names.index(m)
            value, drive = ((end[:, j], end[:, -1]) if predicted is None
                            else (predicted[m], predicted["drive"]))
            used = value + end[:, nf + k] * (self.c[:, s] - drive)
            change = gains[m] * (self.mech_fields[m] - used)[:, None]
            worst = max(worst, float(np.max(np.abs(change) / scale)))
        return worst

    def time_steps(self) -> dict:
        """Accepted and rejected steps so far and the smallest step (year), for run.json and
        the progress line: TR-BDF2's controller, or the fixed steps of the first-order
        scheme."""
        if self.control is not None:
            return {"scheme": self.scheme, "rtol": self.rtol, **self.control.report()}
        dt = float(self.plan.times[1] - self.plan.times[0])
        return {"scheme": "euler", "accepted": self.steps_done, "rejected": 0,
                "smallest_step": dt}

    def at_output(self, n: int) -> None:
        """Bring the mechanics up to date for output at times[n] (one-way: solved only here)."""
        if self.mechanics is not None and not self.plan.mechanics_every_step:
            self.solve_mechanics(self.plan.times[n], all_fields=True)

    # ----- state ------------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """Everything needed to continue exactly, as named arrays."""
        arrays = {name: getattr(self, name) for name in self.STATE}
        if self.mechanics is not None:
            arrays.update({f"mech_{k}": v for k, v in self.mechanics.state().items()})
        if self.mech_fields is not None:
            arrays.update({f"field_{k}": v for k, v in self._all_mech_fields().items()})
        if self.control is not None:
            ctl = self.control
            arrays["trbdf2_control"] = np.array([ctl.h, ctl.accepted, ctl.rejected, ctl.h_min,
                                                 float(ctl._just_rejected), self._order])
            if self._loop_gain is not None:
                arrays["trbdf2_loop_gain"] = np.array(self._loop_gain)
            if self._theta_prev is not None:
                arrays["trbdf2_theta_prev_t"] = np.array([self._theta_prev[0]])
                arrays["trbdf2_theta_prev"] = self._theta_prev[1]
            for i, (t, f) in enumerate(self._mech_hist):
                arrays[f"trbdf2_mech{i}_t"] = np.array([t])
                arrays.update({f"trbdf2_mech{i}_{k}": v for k, v in f.items()})
        return arrays

    def restore(self, arrays: dict[str, np.ndarray], newton_total: int, step: int) -> None:
        """Continue from a `state()` taken at plan.times[step]."""
        self.steps_done = step
        for name in self.STATE:
            setattr(self, name, np.array(arrays[name]))
        if self.mechanics is not None:
            self.mechanics.restore({k[5:]: v for k, v in arrays.items() if k.startswith("mech_")})
        fields = {k[6:]: v for k, v in arrays.items() if k.startswith("field_")}
        self.mech_fields = fields or None
        self.newton_total = newton_total
        if self.control is not None and "trbdf2_control" in arrays:
            values = [float(v) for v in arrays["trbdf2_control"]]
            h, acc, rej, hmin, jr = values[:5]
            self._order = int(values[5]) if len(values) > 5 else 2   # older checkpoints: linear
            ctl = self.control
            ctl.h, ctl.accepted, ctl.rejected, ctl.h_min = h, int(acc), int(rej), hmin
            ctl._just_rejected = bool(jr)
            self._loop_gain = (tuple(float(v) for v in arrays["trbdf2_loop_gain"])
                               if "trbdf2_loop_gain" in arrays else None)
            self._theta_prev = ((float(arrays["trbdf2_theta_prev_t"][0]),
                                 np.array(arrays["trbdf2_theta_prev"]))
                                if "trbdf2_theta_prev" in arrays else None)
            self._mech_hist = [
                (float(arrays[f"trbdf2_mech{i}_t"][0]),
                 {k[len(f"trbdf2_mech{i}_"):]: np.array(v) for k, v in arrays.items()
                  if k.startswith(f"trbdf2_mech{i}_") and k != f"trbdf2_mech{i}_t"})
                for i in range(MECH_HISTORY) if f"trbdf2_mech{i}_t" in arrays]

    def summary_extremes(self) -> dict[str, float]:
        """The J, theta and trsig _min/_max summary columns from the discrete solution
        (`MechanicsSolver.extremes`: per-element values at vertices and quadrature points, not
        the projected vertex fields); empty without mechanics or when the backend predates
        `extremes` (the summary then keeps the vertex-field extremes). Collective under MPI."""
        extremes = getattr(self.mechanics, "extremes", None) if self.mechanics is not None \
            else None
        if extremes is None:
            return {}
        e = extremes()
        return {f"{column}_{which}": e[name][i]
                for column, name in (("J", "J"), ("theta", "theta"), ("trsig", "tr_sigma"))
                for i, which in enumerate(("min", "max"))}

    def _all_mech_fields(self) -> dict[str, np.ndarray]:
        """Every vertex field of the last mechanics solve (computed now if it gave the coupling's
        fields only)."""
        if not set(VERTEX_FIELDS) <= set(self.mech_fields):
            self.mech_fields = self.mechanics.vertex_fields()
        return self.mech_fields

    def output_fields(self) -> dict[str, np.ndarray]:
        """The vertex fields written at an output time (names as in the README)."""
        nv = self.plan.mesh.num_vertices
        fields = {}
        if self.mech_fields is not None:
            m = self._all_mech_fields()
            fields.update(u=m["u"], J=m["J"], Je=m["Je"], Jg=m["Jg"], sigma=m["sigma"],
                          trsig=m["tr_sigma"])
        else:
            fields.update(u=np.zeros((nv, 3)), J=np.ones(nv), Je=np.ones(nv), Jg=np.ones(nv),
                          sigma=np.zeros((nv, 6)), trsig=np.zeros(nv))
        fields.update(theta=self.theta.copy(), k_theta=self.k_theta.copy(), phi=self.phi.copy())
        for i, name in enumerate(self.names):
            fields[name] = self.c[:, i].copy()
        for j, s in enumerate(self.plan.system.inputs):
            if s.name in self.plan.prescribed:
                fields[s.name] = self.inputs[:, j].copy()
        return fields


def _lagrange(points: list[tuple[float, dict]], t: float) -> dict:
    """The fields of the (time, fields) `points` interpolated or extrapolated to time t by the
    Lagrange polynomial through them (the last point's fields when two times coincide)."""
    times = [p[0] for p in points]
    if len(set(times)) < len(times):
        return points[-1][1]
    weights = [float(np.prod([(t - tj) / (ti - tj) for tj in times if tj != ti]))
               for ti in times]
    return {k: sum(w * p[1][k] for w, p in zip(weights, points)) for k in points[-1][1]}
