"""The second-order scheme (time.scheme = "trbdf2"; docs/theory.md §8.6).

Each step of the plan's times is covered by one or more TR-BDF2 steps
(`netdsl.chemistry.trbdf2`, second order, L-stable) of the vertex chemistry with the
trapezoidal θ update (`GrowthLawProtocol.advance`, rule "trapezoidal"). With time.rtol > 0
the step size is controlled by the embedded error estimate on the species and θ (the plan's
times are then the output times; time.dt is the first step, every plan time is hit exactly,
by two even steps where the controller's step would leave a sliver before it, rejected steps
are retried smaller). The stage inputs are extrapolated: θ linearly from the last two states,
the mechanical fields through the mechanics record (`netdsl.driver.record`); when the
mechanics is solved every step, the coupling (`netdsl.driver.coupling`) estimates its error,
repeats the step and rejects it (retried smaller, from the mechanics state it left) while the
estimate exceeds the tolerance. The chemistry is netdsl's point kernels even when the backend
has its own (backward Euler) reaction operator.
Diffusing species are Strang-split around the step (`netdsl.driver.diffusion`); with error
control the splitting's error is estimated by the swapped composition and the larger of it
and the chemistry's estimate counts, per vertex and species.
"""

from __future__ import annotations

import sys

import numpy as np

from netdsl.chemistry.trbdf2 import GAMMA, Controller, error_norm, trbdf2_points
from netdsl.driver.coupling import Coupling
from netdsl.driver.record import MechanicsRecord
from netdsl.driver.scheme import Parts
from netdsl.errors import SolverError
from netdsl.mechanics.growth import NOT_SECOND_ORDER


class TrBdf2:
    """TR-BDF2 steps of the plan's times, error-controlled with `plan.rtol` > 0. `backend`:
    only told, when it has a reaction operator (`reactions`), that it is not used."""

    def __init__(self, parts: Parts, reactions, backend):
        plan = parts.plan
        if reactions is not None and backend.is_root:
            print(f"time.scheme = 'trbdf2': the {backend.name} backend's "
                  "reaction operator is backward Euler only; using netdsl's point kernels on "
                  "the vertices instead", file=sys.stderr)
        if plan.growth is not None and not plan.growth.second_order:
            raise SolverError(NOT_SECOND_ORDER)
        self.parts, self.rtol = parts, float(plan.rtol)
        dt = float(plan.times[1] - plan.times[0])
        self.control = Controller(h_max=dt)
        if plan.first_step > 0:
            self.control.h = min(plan.first_step, dt)
        self.atol = 1e-3 * self.rtol if self.rtol > 0 else 0.0
        self.theta_prev: tuple[float, np.ndarray] | None = None   # (t, theta) before the state
        self.record = MechanicsRecord(parts.drive)
        self.coupling = Coupling(parts, self.record, self.rtol, self.atol)

    def begin(self, t: float) -> None:
        """Record the first mechanics state."""
        self.record.add(t, self.parts.state)

    def step(self, t0: float, t1: float) -> None:
        """Cover t0 → t1 (year) with TR-BDF2 steps: each taken, its mechanics converged
        (`Coupling.converge`) when solved every step, accepted or retried smaller."""
        t, t_end = float(t0), float(t1)
        state, ctl = self.parts.state, self.control
        h = ctl.first()
        retry = False                   # the last try's mechanics state was rejected
        while t < t_end - 1e-12 * max(1.0, abs(t_end)):
            h = self._landing(t, t_end, h)
            c1, theta1, err = self._first_trial(t, h)
            if self.rtol > 0 and not err <= 1.0:
                h = self._reject(h, err, t, "")
                continue
            before = (state.c, state.theta, self.theta_prev)
            self.accept(t, h, c1, theta1)
            if self.parts.plan.mechanics_every_step:
                err, coupling = self.coupling.converge(
                    t, h, err, retry, lambda end: self.repeat(t, h, before, end))
                if self.rtol > 0 and not max(err, coupling) <= 1.0:
                    state.c, state.theta, self.theta_prev = before      # retried smaller
                    h = self._reject(h, max(err, coupling), t, _why(err, coupling))
                    retry = True
                    continue
                retry = False
                self.record.add(t + h, state)
                err = max(err, coupling)
            ctl.accept(h, err)
            t += h
            h = ctl.h

    def _landing(self, t: float, t_end: float, h: float) -> float:
        """The step from t toward t_end: h, all of what is left when h nearly reaches it, half
        of it under error control when h would leave a sliver."""
        if t + 1.05 * h >= t_end:
            return t_end - t
        if self.rtol > 0 and t + 2.0 * h > t_end:
            return 0.5 * (t_end - t)       # two even steps to the output, not h and a sliver
        return h

    def _first_trial(self, t: float, h: float):
        """`trial` from the state at t; under error control a failed one has error inf."""
        try:
            return self.trial(t, h, None)
        except SolverError:
            if self.rtol <= 0:
                raise
            return None, None, np.inf

    def _reject(self, h: float, err: float, t: float, why: str) -> float:
        """The step to retry after one of h (year) with error `err` > 1 from t; a SolverError
        when it falls below 1e-10 of the largest step."""
        h = self.control.reject(h, err)
        if h < 1e-10 * self.control.h_max:
            raise SolverError(f"TR-BDF2 step size fell below {h:.3g} year at t = {t:g}{why}")
        return h

    def trial(self, t: float, h: float, end: tuple[float, dict] | None):
        """One TR-BDF2 step of h (year) from the state at t, the mechanical inputs through
        the record (and `end`, (t + h, fields), for a repeat): (c1 [nv, ns], theta1 [nv], the
        error estimate in the error norm, 0 without error control)."""
        parts, coupling = self.parts, self.coupling
        state = parts.state
        slopes = coupling.slopes() if coupling.local is not None else None
        fields = self._stage_inputs((t, t + GAMMA * h, t + h), t, end, slopes)
        c0 = self._diffuse(state.c, h / 2)
        with parts.timer("chemistry"):
            if coupling.local is not None:
                fields = coupling.stabilizing(c0, fields, h, repeat=end is not None)
            c_g, c1, est = trbdf2_points(coupling.local or parts.compiled, c0, *fields,
                                         parts.p, h)
        c1 = self._diffuse(c1, h / 2)
        if parts.diffusion is not None and self.rtol > 0:
            swapped = parts.diffusion.swapped(
                state.c, t, h, lambda c, start, tau: self._chemistry(
                    c, start, tau, t, end, coupling.kept_slopes(fields)))
            split = c1 - swapped
            est = np.where(np.abs(split) > np.abs(est), split, est)
        return (c1, *self._growth(c1, est))

    def _growth(self, c1: np.ndarray, est: np.ndarray) -> tuple[np.ndarray, float]:
        """theta1 by the trapezoidal rule for the state's c → c1, and the step's error norm
        over the species' estimate `est` and θ's (∂θ1/∂c_s est_s)."""
        state, law = self.parts.state, self.parts.plan.growth
        theta1 = state.theta
        err = error_norm(est, state.c, c1, self.rtol, self.atol) if self.rtol > 0 else 0.0
        if law is not None:
            s = self.parts.drive
            theta1 = law.advance(state.theta, c1[:, s] - state.c[:, s], rule="trapezoidal")
            if self.rtol > 0:
                e_theta = np.abs(law.d_theta_dc(theta1) * est[:, s])
                err = max(err, float(np.max(e_theta / (self.atol + self.rtol * np.abs(theta1)))))
        return theta1, err

    def _chemistry(self, c: np.ndarray, start: float, tau: float, t: float,
                   end: tuple[float, dict] | None, slopes: dict | None) -> np.ndarray:
        """c after a TR-BDF2 step of tau from `start` with the inputs of the step from t
        (the swapped Strang composition's half steps)."""
        fields = self._stage_inputs((start, start + GAMMA * tau, start + tau), t, end, slopes)
        with self.parts.timer("chemistry"):
            return trbdf2_points(self.coupling.local or self.parts.compiled, c, *fields,
                                 self.parts.p, tau)[1]

    def _diffuse(self, c: np.ndarray, tau: float) -> np.ndarray:
        diffusion = self.parts.diffusion
        return c if diffusion is None else diffusion.extrapolated(c, tau)

    def _stage_inputs(self, times, t_now: float, end: tuple[float, dict] | None,
                      slopes: dict | None) -> list[np.ndarray]:
        """The input columns [nv, nf(+)] at each of `times` (the stages of a step from t_now):
        θ extrapolated, the mechanical fields through the record, the kept slopes."""
        parts = self.parts
        current = parts.state.mech_fields
        columns = []
        for s in times:
            mech = self.record.at(s, end, current)
            filled = parts.inputs.fill(s, self._theta_at(s, t_now), mech).copy()
            columns.append(self.coupling.local_columns(filled, mech, slopes))
        return columns

    def _theta_at(self, t: float, t_now: float) -> np.ndarray:
        """θ at t, extrapolated linearly from the states at `theta_prev` and t_now."""
        theta = self.parts.state.theta
        if self.theta_prev is None:
            return theta
        tp, thp = self.theta_prev
        return theta + (t - t_now) * (theta - thp) / (t_now - tp)

    def accept(self, t: float, h: float, c1: np.ndarray, theta1: np.ndarray) -> None:
        """Take the step from t to t + h: c1, theta1 the new state."""
        parts, state = self.parts, self.parts.state
        if parts.plan.growth is not None:
            s = parts.drive
            state.grown(parts.plan.growth, theta1, c1[:, s] - state.c[:, s], h, t + h,
                        parts.plan.mesh.points)
        self.theta_prev = (t, state.theta)
        state.c, state.theta = c1, theta1

    def repeat(self, t: float, h: float, before: tuple, end_fields: dict
               ) -> tuple[float, float]:
        """Repeat the step from `before` (c, θ, θ history at t) with the mechanical inputs
        interpolated to `end_fields` at t + h, and solve the mechanics again; returns the
        relative change of θ and the repeat's own error estimate (species and θ, in the
        step's error norm: the repeat's solution is the one kept, so its estimate counts
        with the first trial's)."""
        state = self.parts.state
        old_theta = state.theta
        state.c, state.theta, self.theta_prev = before
        c1, theta1, err = self.trial(t, h, (t + h, end_fields))
        self.accept(t, h, c1, theta1)
        self.parts.equilibrium.solve(state, t + h, revision=True)
        return float(np.max(np.abs(theta1 - old_theta)) / np.max(np.abs(theta1))), err

    def time_steps(self, steps_done: int) -> dict:
        return {"scheme": "trbdf2", "rtol": self.rtol, **self.control.report()}

    def arrays(self) -> dict[str, np.ndarray]:
        """The controller (with the record's order), the loop gain, θ's history, the record."""
        arrays = {"trbdf2_control": np.array([*self.control.state(), self.record.order])}
        arrays.update(self.coupling.arrays())
        if self.theta_prev is not None:
            arrays["trbdf2_theta_prev_t"] = np.array([self.theta_prev[0]])
            arrays["trbdf2_theta_prev"] = self.theta_prev[1]
        arrays.update(self.record.arrays())
        return arrays

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        values = [float(v) for v in arrays["trbdf2_control"]]
        self.control.restore(*values[:5])
        self.record.restore(arrays, order=int(values[5]))
        self.coupling.restore(arrays)
        self.theta_prev = ((float(arrays["trbdf2_theta_prev_t"][0]),
                            np.array(arrays["trbdf2_theta_prev"]))
                           if "trbdf2_theta_prev" in arrays else None)


def _why(err: float, coupling: float) -> str:
    """What made a two-way step's error exceed the tolerance, for the step-size message."""
    return (" (the two-way coupling's error)" if coupling >= err else
            " (a repeat of the step failed)" if err == np.inf else
            " (the chemistry's error with the corrected stress)")
