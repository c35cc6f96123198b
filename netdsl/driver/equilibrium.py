"""A run's mechanics: the backend's `MechanicsSolver` driven through the growth of theta."""

from __future__ import annotations

import math

import numpy as np

from netdsl.backend import VERTEX_FIELDS, MechanicsSolver, SolveInfo
from netdsl.driver.state import COUPLING_FIELDS, StepState
from netdsl.driver.timing import Timer
from netdsl.errors import SolverError


class Equilibrium:
    """The pressure ramp, the equilibrium at each new theta (a failed Newton solve retried with
    the theta increment cut in halves, up to `plan.max_cuts` times), the Newton count, and what
    outputs and checkpoints read of the mechanics. Collective under MPI."""

    def __init__(self, solver: MechanicsSolver, plan, timer: Timer):
        self.solver, self.timer = solver, timer
        self.pressure, self.ramp_steps, self.max_cuts = plan.pressure, plan.ramp_steps, \
            plan.max_cuts
        self.newton_total = 0

    def ramp(self, theta: np.ndarray, start: float = 0.0, end: float = 1.0) -> None:
        """Apply the pressure load from the fraction `start` to `end` of it at theta [nv], in
        equal increments (`ramp_steps` over the whole load, rounded up, at least one)."""
        n = max(1, math.ceil(self.ramp_steps * (end - start) - 1e-9))
        for i in range(1, n + 1):
            with self.timer("mechanics"):
                try:
                    info = self.solver.solve(theta, self.pressure
                                             * (start * n + (end - start) * i) / n)
                except SolverError as err:
                    raise SolverError(f"pressure ramp step {i}/{n} did not converge: {err}; "
                                      + self.hint(ramp=True)) from None
                self._account(info)

    def solve(self, state: StepState, t: float, all_fields: bool = False,
              revision: bool = False) -> None:
        """Equilibrium at state.theta, from the last converged state at state.theta_mech
        (updated); state.mech_fields then holds the coupling's fields "J" and "tr_sigma" (all
        of them with `all_fields`). `revision`: the solve re-solves the step of the last one
        with corrected theta (`MechanicsSolver.solve`)."""
        theta = state.theta
        start, fraction, done = state.theta_mech, 1.0, 0.0
        cuts = 0
        with self.timer("mechanics"):
            while done < 1.0:
                target = min(1.0, done + fraction)
                trial = start + target * (theta - start)
                try:
                    info = self.solver.solve(trial, self.pressure,
                                             revision=revision and not done)
                except SolverError as err:
                    cuts += 1
                    if cuts > self.max_cuts:
                        raise SolverError(f"mechanics did not converge at t = {t:g} year after "
                                          f"{self.max_cuts} cuts of the growth increment: "
                                          f"{err}; {self.hint(ramp=False)}") from None
                    fraction /= 2
                    continue
                self._account(info)
                done = target
                state.theta_mech = trial
            state.mech_fields = self.solver.vertex_fields(None if all_fields
                                                          else COUPLING_FIELDS)

    def hint(self, ramp: bool) -> str:
        """What to try after a failed solve of the pressure ramp (`ramp`) or of a growth
        increment, naming the scene keys and their values."""
        tries = []
        if ramp and self.ramp_steps < 10000:
            tries.append(f"more load steps (boundary.pressure.ramp_steps = {self.ramp_steps}, "
                         f"e.g. --set boundary.pressure.ramp_steps="
                         f"{min(10000, 2 * self.ramp_steps)})")
        if not ramp:
            if self.max_cuts < 30:
                tries.append(f"more halvings of the increment (solver.max_cuts = "
                             f"{self.max_cuts}, e.g. --set solver.max_cuts="
                             f"{min(30, self.max_cuts + 4)})")
            tries.append("a smaller time.dt")
        if self.pressure:
            tries.append(f"a lower pressure (boundary.pressure.value = {self.pressure:g} MPa)")
        return "try " + ", ".join(tries[:-1]) + (" or " if len(tries) > 1 else "") + tries[-1]

    def _account(self, info: SolveInfo) -> None:
        self.newton_total += info.iterations
        self.timer.seconds["mechanics: assembly"] += info.time_assembly
        self.timer.seconds["mechanics: solve"] += info.time_solve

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
        """The solver's converged state, keys prefixed "mech_" (checkpoints)."""
        return {f"mech_{k}": v for k, v in self.solver.state().items()}

    def restore(self, arrays: dict[str, np.ndarray], newton_total: int) -> None:
        """Continue from the "mech_" arrays of a checkpoint, with its Newton count."""
        self.solver.restore({k[5:]: v for k, v in arrays.items() if k.startswith("mech_")})
        self.newton_total = newton_total
