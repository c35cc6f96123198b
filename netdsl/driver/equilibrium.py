"""A run's mechanics: the backend's `MechanicsSolver` driven through the growth of theta."""

from __future__ import annotations

import math

import numpy as np

from netdsl.backend import VERTEX_FIELDS, MechanicsSolver, SolveInfo
from netdsl.driver.state import COUPLING_FIELDS, StepState
from netdsl.driver.timing import Timer
from netdsl.errors import SolverError


# An increment that converges in at most this many Newton iterations lets the next one double.
EASY_ITERATIONS = 5
STOPS = ("residual", "absolute", "increment", "round-off")      # SolveInfo.stop


class Stuck(SolverError):
    """A load path that `advance` could not finish: the last error, the fraction of the path
    reached, the increment last tried (fractions of the path), the increments that converged
    and the halvings of the first increment that the last one was."""

    def __init__(self, error: SolverError, reached: float, tried: float, steps: int,
                 cuts: int):
        super().__init__(str(error))
        self.error, self.reached, self.tried, self.steps, self.cuts = (error, reached, tried,
                                                                        steps, cuts)


def advance(solve, divisions: int, max_cuts: int) -> list:
    """Carry a load path from 0 to 1 in increments: `solve(k, n)` solves at the fraction k/n
    (integers, n = divisions·2^max_cuts, so that without cuts the loads are those of equal
    steps to the last bit) and returns its SolveInfo. The first increment is 1/`divisions`; a
    solve that fails (SolverError) is retried with the increment halved, down to 1/2^max_cuts of
    the first (a failure there stops); a success in at most EASY_ITERATIONS Newton iterations
    doubles the next increment, up to the first one (larger ones moved the paper's aneurysm
    summaries by 1e-7: docs/theory.md §7.3). Returns the SolveInfo of each success; raises
    `Stuck`."""
    nominal = 1 << max_cuts
    k, n, step = 0, divisions * nominal, nominal             # position k/n, increment step/n
    infos = []
    while k < n:
        step = min(step, n - k)
        try:
            info = solve(k + step, n)
        except SolverError as err:
            if step == 1:
                raise Stuck(err, k / n, step / n, len(infos), max_cuts) from None
            step //= 2
            continue
        infos.append(info)
        k += step
        if info.iterations <= EASY_ITERATIONS:
            step = min(2 * step, nominal)
    return infos


class Equilibrium:
    """The pressure ramp, the equilibrium at each new theta (both by `advance`: increments cut
    on failure, down to 1/2^`plan.max_cuts` of the first one, grown back after easy solves), the
    Newton count and its stops, and what outputs and checkpoints read of the mechanics.
    Collective under MPI."""

    def __init__(self, solver: MechanicsSolver, plan, timer: Timer):
        self.solver, self.timer = solver, timer
        self.pressure, self.ramp_steps, self.max_cuts = plan.pressure, plan.ramp_steps, \
            plan.max_cuts
        self.newton_total = 0
        self.stops = dict.fromkeys(STOPS, 0)    # solves ended by each Newton test

    def ramp(self, theta: np.ndarray, start: float = 0.0, end: float = 1.0) -> None:
        """Raise the pressure from start·p to end·p at theta [nv] by `advance`: first
        increment 1/ramp_steps of the load (of the span end − start, in a whole number of
        steps, rounded up, at least one)."""
        p, span = self.pressure, end - start
        n = max(1, math.ceil(self.ramp_steps * span - 1e-9))

        def at(k: int, n: int):
            info = self.solver.solve(theta, p * (start * n + span * k) / n)
            self.account(info)
            return info

        with self.timer("mechanics"):
            try:
                advance(at, n, self.max_cuts)
            except Stuck as err:
                reached = p * (start + span * err.reached)
                raise SolverError(
                    f"pressure ramp stopped at {reached:g} MPa of {p * end:g} MPa after "
                    f"{err.steps} converged load steps, with the step halved {err.cuts} times "
                    f"(last tried {p * span * err.tried:.3g} MPa): {err.error}; "
                    + self.hint(ramp=True)) from None

    def solve(self, state: StepState, t: float, all_fields: bool = False,
              revision: bool = False) -> None:
        """Equilibrium at state.theta, from the last converged state at state.theta_mech
        (updated; in increments by `advance`, the whole increment first); state.mech_fields
        then holds the coupling's fields "J" and "tr_sigma" (all of them with `all_fields`).
        `revision`: the solve re-solves the step of the last one with corrected theta
        (`MechanicsSolver.solve`)."""
        theta, start = state.theta, state.theta_mech

        def at(k: int, n: int):
            trial = start + (k / n) * (theta - start)
            info = self.solver.solve(trial, self.pressure,      # revision: the first part only
                                     revision=revision and state.theta_mech is start)
            self.account(info)
            state.theta_mech = trial
            return info

        with self.timer("mechanics"):
            try:
                advance(at, 1, self.max_cuts)
            except Stuck as err:
                raise SolverError(
                    f"mechanics did not converge at t = {t:g} year after {err.steps} converged "
                    f"parts ({err.reached:.3g} of the growth increment), with the increment "
                    f"halved {err.cuts} times (last tried {err.tried:.3g} of it): {err.error}; "
                    f"{self.hint(ramp=False)}") from None
            state.mech_fields = self.solver.vertex_fields(None if all_fields
                                                          else COUPLING_FIELDS)

    def hint(self, ramp: bool) -> str:
        """What to try after a failed solve of the pressure ramp (`ramp`) or of a growth
        increment, naming the scene keys and their values."""
        tries = []
        if self.max_cuts < 30:
            tries.append(f"more halvings of the {'load step' if ramp else 'increment'} "
                         f"(solver.max_cuts = {self.max_cuts}, e.g. --set solver.max_cuts="
                         f"{min(30, self.max_cuts + 4)})")
        if ramp and self.ramp_steps < 10000:
            tries.append(f"smaller load steps (boundary.pressure.ramp_steps = "
                         f"{self.ramp_steps}, e.g. --set boundary.pressure.ramp_steps="
                         f"{min(10000, 10 * self.ramp_steps)})")
        if not ramp:
            tries.append("a smaller time.dt")
        if self.pressure:
            tries.append(f"a lower pressure (boundary.pressure.value = {self.pressure:g} MPa)")
        return "try " + ", ".join(tries[:-1]) + (" or " if len(tries) > 1 else "") + tries[-1]

    def account(self, info: SolveInfo) -> None:
        """Count a solve's Newton iterations, its stop and its times."""
        self.newton_total += info.iterations
        if info.stop:
            self.stops[info.stop] += 1
        self.timer.seconds["mechanics: assembly"] += info.time_assembly
        self.timer.seconds["mechanics: solve"] += info.time_solve - info.time_setup
        if info.time_setup:
            self.timer.seconds["mechanics: preconditioner"] += info.time_setup

    def complete(self, state: StepState) -> dict[str, np.ndarray]:
        """Every vertex field of the last solve (computed now, into state.mech_fields, if it
        gave the coupling's fields only)."""
        if not set(VERTEX_FIELDS) <= set(state.mech_fields):
            state.mech_fields = self.solver.vertex_fields()
        return state.mech_fields

    def volume(self) -> float:
        """Deformed volume (mm^3)."""
        return self.solver.volume()

    def summary_extremes(self) -> dict[str, float]:
        """The J, theta and trsig _min/_max summary columns from the discrete solution
        (`MechanicsSolver.extremes`: per-element values at vertices and quadrature points, not
        the projected vertex fields)."""
        e = self.solver.extremes()
        return {f"{column}_{which}": e[name][i]
                for column, name in (("J", "J"), ("theta", "theta"), ("trsig", "tr_sigma"))
                for i, which in enumerate(("min", "max"))}

    def arrays(self) -> dict[str, np.ndarray]:
        """The solver's converged state, keys prefixed "mech_", and "newton_stops" (the counts
        of `stops` in the order of STOPS) (checkpoints)."""
        return {**{f"mech_{k}": v for k, v in self.solver.state().items()},
                "newton_stops": np.array([self.stops[s] for s in STOPS])}

    def restore(self, arrays: dict[str, np.ndarray], newton_total: int) -> None:
        """Continue from the "mech_" arrays and "newton_stops" of a checkpoint, with its Newton
        count."""
        self.solver.restore({k[5:]: v for k, v in arrays.items() if k.startswith("mech_")})
        self.newton_total = newton_total
        counts = arrays.get("newton_stops", np.zeros(len(STOPS)))  # none in older checkpoints
        self.stops = dict(zip(STOPS, (int(n) for n in counts)))
