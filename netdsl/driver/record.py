"""The mechanics record of a TR-BDF2 run: the last mechanics states in time, and the Lagrange
polynomial through them that gives the stage inputs between solves."""

from __future__ import annotations

from typing import Callable

import numpy as np

from netdsl.driver.state import COUPLING_FIELDS, StepState

#: mechanics states kept for the two-way TR-BDF2 inputs, extrapolated in time through the last
#: two (linear) or three (quadratic), whichever predicted the latest solve better
MECH_HISTORY = 3


def lagrange(points: list[tuple[float, dict]], t: float) -> dict:
    """The fields of the (time, fields) `points` interpolated or extrapolated to time t by the
    Lagrange polynomial through them (the last point's fields when two times coincide)."""
    times = [p[0] for p in points]
    if len(set(times)) < len(times):
        return points[-1][1]
    weights = [float(np.prod([(t - tj) / (ti - tj) for tj in times if tj != ti]))
               for ti in times]
    return {k: sum(w * p[1][k] for w, p in zip(weights, points)) for k in points[-1][1]}


class MechanicsRecord:
    """The last `MECH_HISTORY` mechanics states (t, {"J", "tr_sigma" [nv], "drive" [nv]: the
    species that drives growth, column `drive` of c; no "drive" without growth}), and how many
    of them (`order`: 2 linear, 3 quadratic) the inputs are interpolated through."""

    def __init__(self, drive: int | None):
        self.drive = drive
        self.history: list[tuple[float, dict]] = []
        self.order = 2

    def snapshot(self, state: StepState) -> dict[str, np.ndarray]:
        """Copies of the state's coupling fields and driving species."""
        fields = {k: state.mech_fields[k].copy() for k in COUPLING_FIELDS}
        if self.drive is not None:
            fields["drive"] = state.c[:, self.drive].copy()
        return fields

    def add(self, t: float, state: StepState) -> None:
        """Record the state at time t (year), once it has mechanics."""
        if state.mech_fields is not None:
            self.history = (self.history + [(t, self.snapshot(state))])[-MECH_HISTORY:]

    def at(self, t: float, end: tuple[float, dict] | None, current: dict | None) -> dict | None:
        """The fields at time t: the Lagrange polynomial through the last `order` states (with
        `end`, a repeat's end values, as the last one); `current` before any state."""
        points = self.history + ([end] if end is not None else [])
        if not points:
            return current
        return lagrange(points[-self.order:], t)

    def last_two(self) -> tuple[dict, dict] | None:
        """The fields of the last two states, or None before two."""
        if len(self.history) < 2:
            return None
        return self.history[-2][1], self.history[-1][1]

    def choose_order(self, t1: float, error: Callable[[dict], float]) -> None:
        """After the first mechanics solve of the step ending at t1: interpolate through two
        states or three, whichever would have predicted this solve with the smaller `error`
        of its predicted fields (linear suits a field that turns or oscillates from step to
        step, quadratic a smooth one); unchanged before three states."""
        if len(self.history) < 3:
            return
        errors = {n: error(lagrange(self.history[-n:], t1)) for n in (2, 3)}
        self.order = min(errors, key=errors.get)

    def arrays(self) -> dict[str, np.ndarray]:
        """The states as "trbdf2_mech{i}_t" and "trbdf2_mech{i}_{field}" arrays."""
        arrays = {}
        for i, (t, f) in enumerate(self.history):
            arrays[f"trbdf2_mech{i}_t"] = np.array([t])
            arrays.update({f"trbdf2_mech{i}_{k}": v for k, v in f.items()})
        return arrays

    def restore(self, arrays: dict[str, np.ndarray], order: int) -> None:
        """Continue from `arrays()` and the order saved with them."""
        self.order = order
        self.history = [
            (float(arrays[f"trbdf2_mech{i}_t"][0]),
             {k[len(f"trbdf2_mech{i}_"):]: np.array(v) for k, v in arrays.items()
              if k.startswith(f"trbdf2_mech{i}_") and k != f"trbdf2_mech{i}_t"})
            for i in range(MECH_HISTORY) if f"trbdf2_mech{i}_t" in arrays]
