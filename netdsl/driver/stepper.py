"""The growth stepper: one scene run's state stepped through the plan's times (docs/theory.md
§8), by the first-order scheme (`netdsl.driver.euler`, the paper's) or TR-BDF2
(`netdsl.driver.trbdf2`, time.scheme = "trbdf2"), with the mechanics (`Equilibrium`) solved
every step when two-way coupled and otherwise only at the output times.

Shapes: nv vertices, ns solved species.
"""

from __future__ import annotations

import numpy as np

from netdsl.backend import Backend
from netdsl.codegen import compile_system
from netdsl.driver.diffusion import SplitDiffusion
from netdsl.driver.equilibrium import Equilibrium
from netdsl.driver.euler import Euler
from netdsl.driver.inputs import InputColumns
from netdsl.driver.scheme import Parts, TimeScheme
from netdsl.driver.state import StepState
from netdsl.driver.timing import Timer
from netdsl.driver.trbdf2 import TrBdf2
from netdsl.scene.plan import Plan


class GrowthStepper:
    """The state (`StepState`) of one scene run, its time scheme (`TimeScheme`) and what
    outputs and checkpoints read of them."""

    def __init__(self, plan: Plan, backend: Backend, timer: Timer):
        system, mesh = plan.system, plan.mesh
        with timer("compile"):
            compiled = compile_system(system)
        names = [s.name for s in system.states]
        p = np.asarray(system.param_values, dtype=np.float64)
        state = StepState.initial(system.initial, mesh.num_vertices)
        inputs = InputColumns(system, compiled, mesh.points, p, plan.prescribed)
        diffusion = SplitDiffusion.build(plan, names, backend, timer)
        reactions = None
        if system.states:
            with timer("setup"):
                reactions = backend.reactions(mesh, system)
        equilibrium = None
        if plan.mechanics is not None:
            with timer("setup"):
                equilibrium = Equilibrium(backend.mechanics(mesh, plan.mechanics), plan, timer)
        self.parts = Parts(plan, timer, compiled, p, names, state, inputs, diffusion,
                           equilibrium)
        self.scheme: TimeScheme = (TrBdf2(self.parts, reactions, backend)
                                   if plan.scheme == "trbdf2" else Euler(self.parts, reactions))
        self.steps_done = 0              # index into plan.times of the current state

    @property
    def names(self) -> list[str]:
        """The solved species, c's columns."""
        return self.parts.names

    @property
    def state(self) -> StepState:
        return self.parts.state

    @property
    def mechanics(self):
        """The backend's MechanicsSolver (None without mechanics)."""
        equilibrium = self.parts.equilibrium
        return None if equilibrium is None else equilibrium.solver

    @property
    def newton_total(self) -> int:
        """Newton iterations of every mechanics solve so far."""
        equilibrium = self.parts.equilibrium
        return 0 if equilibrium is None else equilibrium.newton_total

    @property
    def newton_stops(self) -> dict[str, int]:
        """Mechanics solves so far ended by each Newton test (`Equilibrium.stops`)."""
        equilibrium = self.parts.equilibrium
        return {} if equilibrium is None else dict(equilibrium.stops)

    def start(self) -> None:
        """The state at t = 0: pressure ramp and the first equilibrium (when mechanics is on)."""
        parts, state = self.parts, self.parts.state
        if parts.equilibrium is not None:
            if parts.plan.pressure:
                parts.equilibrium.ramp(state.theta_mech)
            parts.equilibrium.solve(state, 0.0)
            self.scheme.begin(0.0)
        parts.inputs.fill(0.0, state.theta, state.mech_fields)

    def step(self, n: int) -> None:
        """Advance from times[n-1] to times[n]."""
        self.steps_done = n
        times = self.parts.plan.times
        self.scheme.step(times[n - 1], times[n])

    def at_output(self, n: int) -> None:
        """Bring the mechanics up to date for output at times[n] (one-way: solved only here)."""
        parts = self.parts
        if parts.equilibrium is not None and not parts.plan.mechanics_every_step:
            parts.equilibrium.solve(parts.state, parts.plan.times[n], all_fields=True)

    def time_steps(self) -> dict:
        """Accepted and rejected steps so far and the smallest step (year) (`TimeScheme`)."""
        return self.scheme.time_steps(self.steps_done)

    # ----- checkpoints ------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """Everything needed to continue exactly, as named arrays (collective under MPI)."""
        parts, state = self.parts, self.parts.state
        arrays = state.arrays()
        if parts.equilibrium is not None:
            arrays.update(parts.equilibrium.arrays())
        if state.mech_fields is not None:
            arrays.update({f"field_{k}": v
                           for k, v in parts.equilibrium.complete(state).items()})
        arrays.update(self.scheme.arrays())
        return arrays

    def restore(self, arrays: dict[str, np.ndarray], newton_total: int, step: int) -> None:
        """Continue from `arrays()` taken at plan.times[step]."""
        parts, state = self.parts, self.parts.state
        self.steps_done = step
        state.restore(arrays)
        if parts.equilibrium is not None:
            parts.equilibrium.restore(arrays, newton_total)
        fields = {k[6:]: v for k, v in arrays.items() if k.startswith("field_")}
        state.mech_fields = fields or None
        self.scheme.restore(arrays)

    # ----- outputs ----------------------------------------------------------------------------
    def output_fields(self) -> dict[str, np.ndarray]:
        """The vertex fields written at an output time (names as in docs/guide/scenes.md)."""
        parts, state = self.parts, self.parts.state
        nv = len(state.theta)
        if state.mech_fields is not None:
            m = parts.equilibrium.complete(state)
            fields = dict(u=m["u"], J=m["J"], Je=m["Je"], Jg=m["Jg"], sigma=m["sigma"],
                          trsig=m["tr_sigma"])
        else:
            fields = dict(u=np.zeros((nv, 3)), J=np.ones(nv), Je=np.ones(nv), Jg=np.ones(nv),
                          sigma=np.zeros((nv, 6)), trsig=np.zeros(nv))
        fields.update(theta=state.theta.copy(), k_theta=state.k_theta.copy(),
                      phi=state.phi.copy())
        for i, name in enumerate(parts.names):
            fields[name] = state.c[:, i].copy()
        fields.update(parts.inputs.prescribed_fields())
        return fields

    def summary_extremes(self) -> dict[str, float]:
        """The J, theta and trsig _min/_max summary columns of the discrete solution
        (`Equilibrium.summary_extremes`); empty without mechanics. Collective under MPI."""
        equilibrium = self.parts.equilibrium
        return {} if equilibrium is None else equilibrium.summary_extremes()

    def volume(self) -> float:
        """The deformed volume (mm^3); the mesh's without mechanics."""
        equilibrium = self.parts.equilibrium
        return self.parts.plan.mesh.volume() if equilibrium is None else equilibrium.volume()
