"""How a TR-BDF2 step couples the vertex chemistry to the mechanics (docs/theory.md §8.6).

The stage inputs are extrapolated through the mechanics record (`netdsl.driver.record`), so
the coupling does not lag at second order. Two-way, tr σ and J of the stages also respond at
each vertex to the species that drives growth (`OdeSystem.with_local_response`, a secant slope
kept where it damps the loop, `stabilizing`), and with time.rtol > 0 the coupling's own error
is estimated after the mechanics solve, on every solved species (`error`). The step is
repeated with the mechanical fields interpolated to new end values while that estimate
exceeds the tolerance (up to `AUTO_CORRECTIONS` times) and coupling.iterations − 1 times in
any case (`converge`): the first repeat's end values the freshly solved fields, relaxed by the
loop gain the last twice-repeated step measured (`first_relaxation`), the later ones
Anderson's iterate (`netdsl.driver.acceleration`).

Shapes: nv vertices, ns solved species, nf input columns of the network (`OdeSystem.inputs`),
the local-response columns (one slope per responding field, then the driving species) after
them.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from netdsl.chemistry.trbdf2 import trbdf2_points
from netdsl.codegen import compile_system
from netdsl.driver.acceleration import Anderson
from netdsl.driver.record import MechanicsRecord
from netdsl.driver.state import COUPLING_FIELDS
from netdsl.errors import SolverError

#: repeats of a two-way TR-BDF2 step (the first with the solved mechanical inputs, relaxed,
#: the later ones Anderson-accelerated) while the coupling's error estimate exceeds the tolerance
#: (time.rtol > 0), beyond coupling.iterations − 1
AUTO_CORRECTIONS = 3

#: secant pairs kept by the Anderson acceleration of a two-way step's repeats
ANDERSON_MEMORY = 3


class Coupling:
    """The coupling of one run's TR-BDF2 steps (`parts`: `netdsl.driver.scheme.Parts`) to its
    mechanics `record`, with the step's error norm (rtol, atol). `local` is the compiled
    network with the local-response columns, None when the chemistry does not read the
    mechanics (one-way: then only the extrapolated inputs)."""

    def __init__(self, parts, record: MechanicsRecord, rtol: float, atol: float):
        plan = parts.plan
        self.parts, self.state, self.record = parts, parts.state, record
        self.rtol, self.atol = rtol, atol
        two_way = plan.coupling == "two-way"
        self.iterations = plan.fixed_point.iterations if two_way else 1
        self.tolerance = plan.fixed_point.tolerance
        self.local, self.responding = None, ()
        law, system = plan.growth, plan.system
        if two_way and law is not None:
            self.responding = tuple(s.name for s in system.inputs if s.name in COUPLING_FIELDS)
            if self.responding:
                with parts.timer("compile"):
                    self.local = compile_system(
                        system.with_local_response(law.species, self.responding))
        self._trial = None           # (end-time input columns, ∂c/∂m) of the last trial
        self._raw_gains = {}         # ∂c(t + h)/∂m with the slopes off, of the step's first trial
        self._loop_gain = None       # (G, h): the coupling loop's gain in the last step of h

    # ----- the local response -----------------------------------------------------------------
    def slopes(self) -> dict[str, np.ndarray]:
        """Per vertex, the response d m / d c_s of each mechanical input m to the driving
        species, estimated from the last two mechanics states (a secant, regularized where c_s
        hardly changed): m' = Δm Δc / (Δc² + ε²), ε the error scale of c_s."""
        last = self.record.last_two()
        if last is None:
            return {m: np.zeros(len(self.state.theta)) for m in self.responding}
        f0, f1 = last
        dc = f1["drive"] - f0["drive"]
        eps = self.atol + self.rtol * np.maximum(np.abs(f0["drive"]), np.abs(f1["drive"]))
        w = dc / (dc * dc + eps * eps + 1e-300)
        return {m: (f1[m] - f0[m]) * w for m in self.responding}

    def local_columns(self, columns: np.ndarray, mech: dict | None, slopes: dict | None
                      ) -> np.ndarray:
        """The input columns [nv, nf] with the local-response columns (`slopes`, then the
        driving species of `mech`; zeros without a recorded state) when two-way."""
        if self.local is None:
            return columns
        if mech is None or "drive" not in mech:
            return np.column_stack([columns] + [0.0 * columns[:, 0]] * (len(slopes) + 1))
        return np.column_stack([columns] + [slopes[m] for m in self.responding]
                               + [mech["drive"]])

    def kept_slopes(self, fields: list[np.ndarray]) -> dict[str, np.ndarray] | None:
        """The slopes a step kept (`stabilizing`), from its stage columns `fields`."""
        if self.local is None:
            return None
        nf = self.parts.compiled.nf
        return {m: fields[-1][:, nf + k] for k, m in enumerate(self.responding)}

    def stabilizing(self, c0: np.ndarray, fields: list, h: float, repeat: bool = False
                    ) -> list:
        """The stage input columns with each slope m' kept only where the loop it closes is
        a negative feedback over the step: m' · ∂c_s(t + h)/∂m < 0, the derivative by a
        finite difference of the step with the slopes off (a positive feedback is no source
        of instability for the staggered inputs, and a secant slope of the wrong sign would
        make the stage solves nearly singular). Every species' sensitivity ∂c(t + h)/∂m
        [nv, ns], with the kept slope, is kept for `error`. A `repeat` of the step (the same
        state, h and slopes; only the end inputs moved, by the coupling's error) keeps the
        derivatives of its first trial instead of differencing again."""
        if not (repeat and self._raw_gains):
            self._raw_gains = {}
            self._raw_gains = self._sensitivities(c0, fields, h)
        nf, s = self.parts.compiled.nf, self.record.drive
        out, gains = [f.copy() for f in fields], {}
        for k, m in enumerate(self.responding):
            gain = self._raw_gains[m]
            for f in out:
                f[:, nf + k] = np.where(f[:, nf + k] * gain[:, s] < 0.0, f[:, nf + k], 0.0)
            slope = out[-1][:, nf + k]
            # with the kept slope, the implicit loop through the driving species:
            # δc = gain δm / (1 − slope gain_s) for every species
            gains[m] = gain / (1.0 - slope * gain[:, s])[:, None]
        self._trial = (out[-1], gains)
        return out

    def _sensitivities(self, c0: np.ndarray, fields: list, h: float) -> dict[str, np.ndarray]:
        """∂c(t + h)/∂m [nv, ns] of the step with the slopes off, by a forward difference in
        each responding field m."""
        nf, p = self.parts.compiled.nf, self.parts.p
        off = [f.copy() for f in fields]
        for f in off:
            f[:, nf:nf + len(self.responding)] = 0.0
        base = trbdf2_points(self.local, c0, *off, p, h)[1]
        raw = {}
        for m in self.responding:
            j = self.parts.compiled.input_names.index(m)
            delta = 1e-6 * (1.0 + float(np.max(np.abs(off[-1][:, j]))))
            bumped = [f.copy() for f in off]
            for f in bumped:
                f[:, j] += delta
            raw[m] = (trbdf2_points(self.local, c0, *bumped, self.parts.p, h)[1] - base) / delta
        return raw

    # ----- the coupling's error ---------------------------------------------------------------
    def error(self, predicted: dict | None = None) -> float:
        """The coupling's share of the local error, in the units of the step's error norm:
        per vertex and solved species i, |∂c_i(t + h)/∂m · (m solved − m used at t + h)| /
        (atol + rtol |c_i|) for each mechanical input m (the change a repeat of the step with
        the solved inputs would make, to first order), the largest; 0 without error control or
        a mechanical input. With `predicted` (fields m and "drive"), for those inputs instead
        of the ones the step used."""
        if self.local is None or self.rtol <= 0 or self._trial is None:
            return 0.0
        end, gains = self._trial
        state, compiled, s = self.state, self.parts.compiled, self.record.drive
        nf = compiled.nf
        scale = self.atol + self.rtol * np.abs(state.c)
        worst = 0.0
        for k, m in enumerate(self.responding):
            j = compiled.input_names.index(m)
            value, drive = ((end[:, j], end[:, -1]) if predicted is None
                            else (predicted[m], predicted["drive"]))
            used = value + end[:, nf + k] * (state.c[:, s] - drive)
            change = gains[m] * (state.mech_fields[m] - used)[:, None]
            worst = max(worst, float(np.max(np.abs(change) / scale)))
        return worst

    def choose_order(self, t1: float) -> None:
        """The record's interpolation order by the error its prediction of the solve at t1
        would have had (`MechanicsRecord.choose_order`)."""
        if self._trial is not None:
            self.record.choose_order(t1, self.error)

    def weights(self) -> np.ndarray:
        """Per vertex and coupling field (`COUPLING_FIELDS` order, concatenated [nf·nv]), the
        largest |∂c_i(t + h)/∂m| / (atol + rtol |c_i|) over the solved species i of the last
        trial (0 for a field no species responds to): a change of m there by 1/weight is one
        unit of the coupling's error (`error`). Without that estimate (no error control or no
        local response), 1 / the field's largest magnitude."""
        state = self.state
        nv = len(state.theta)
        if self._trial is None or self.rtol <= 0:
            return np.concatenate([np.full(nv, 1.0 / (np.max(np.abs(state.mech_fields[m]))
                                                      + 1e-300)) for m in COUPLING_FIELDS])
        _, gains = self._trial
        scale = self.atol + self.rtol * np.abs(state.c)
        return np.concatenate([np.max(np.abs(gains[m]) / scale, axis=1) if m in gains
                               else np.zeros(nv) for m in COUPLING_FIELDS])

    # ----- the repeats of a step --------------------------------------------------------------
    def first_relaxation(self, h: float) -> float:
        """ω of a step's first repeat: 1/(1 − G) for the loop gain G along its first residual
        measured in the last step that repeated twice (`Anderson.gain`), scaled to the step h
        (the gain grows with the step), within [0.05, 1]; 1 (the solved fields) before any."""
        if self._loop_gain is None:
            return 1.0
        gain, h_then = self._loop_gain
        scaled = gain * h / h_then
        return min(1.0, max(0.05, 1.0 / (1.0 - scaled))) if scaled < 1.0 else 1.0

    def end_inputs(self, repeats: Anderson, used: dict, weights: np.ndarray) -> dict:
        """The mechanical fields at the step's end for its next repeat: the Anderson iterate
        (`repeats`, `weights` of `weights()`) from the fields the last pass `used` and those
        it solved; the driving species as the last pass left it."""
        solved = self.record.snapshot(self.state)
        x = repeats.next(np.concatenate([used[m] for m in COUPLING_FIELDS]),
                         np.concatenate([solved[m] for m in COUPLING_FIELDS]), weights)
        end = dict(zip(COUPLING_FIELDS, np.split(x, len(COUPLING_FIELDS))))
        if "drive" in solved:
            end["drive"] = solved["drive"]
        return end

    def converge(self, t: float, h: float, err: float, revision: bool,
                 repeat: Callable[[dict], tuple[float, float]]) -> tuple[float, float]:
        """After a step from t to t + h was taken with error `err`: solve its mechanics
        (`revision`: replacing the state of a rejected try), then repeat it (`repeat(end
        fields)` → (relative change of θ, the repeat's error)) while the coupling asks for it.
        Returns the step's error (the largest of its passes'; inf when a repeat failed under
        error control) and the coupling's error after the last pass."""
        state = self.state
        used = self.record.at(t + h, None, state.mech_fields)      # the end inputs it used
        self.parts.equilibrium.solve(state, t + h, revision=revision)
        coupling, passes, limit = self.error(), 0, self.iterations - 1
        self.choose_order(t + h)
        repeats = weights = None
        while passes < limit + (AUTO_CORRECTIONS if coupling > 1.0 else 0):
            if repeats is None:
                repeats = Anderson(ANDERSON_MEMORY, self.first_relaxation(h))
                weights = self.weights()
            used = self.end_inputs(repeats, used, weights)
            try:
                change, err_repeat = repeat(used)
            except SolverError:
                if self.rtol <= 0:
                    raise
                err = np.inf                # retried smaller, like a failed trial
                break
            err = max(err, err_repeat)
            passes += 1
            before, coupling = coupling, self.error()
            if change < self.tolerance or (passes >= limit and (
                    coupling <= 1.0 or (passes > 1 and coupling > before))):
                break
        if repeats is not None and (gain := repeats.gain(weights)) is not None:
            self._loop_gain = (gain, h)
        return err, coupling

    def arrays(self) -> dict[str, np.ndarray]:
        """The loop gain last measured, as "trbdf2_loop_gain" (checkpoints)."""
        return {} if self._loop_gain is None else {"trbdf2_loop_gain": np.array(self._loop_gain)}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        self._loop_gain = (tuple(float(v) for v in arrays["trbdf2_loop_gain"])
                           if "trbdf2_loop_gain" in arrays else None)
