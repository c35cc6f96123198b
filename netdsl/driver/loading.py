"""Mechanics alone (a scene without a model): the follower pressure ramped along the load path.

The plan's times are load fractions 0..1 (one step per output interval, FEBio's pseudo-time of
a quasi-static analysis); each step applies the load from one fraction to the next
(`Equilibrium.ramp`). There is no chemistry and no growth (theta = 1). `LoadStepper` offers the
run manager what `GrowthStepper` offers.
"""

from __future__ import annotations

import numpy as np

from netdsl.backend import Backend
from netdsl.driver.equilibrium import Equilibrium
from netdsl.driver.timing import Timer
from netdsl.scene.plan import Plan

FIELDS = ("u", "J", "Je", "Jg", "sigma")


class LoadStepper:
    """The mechanics of a load path: the equilibrium at each load fraction of plan.times."""

    names: list[str] = []           # no species

    def __init__(self, plan: Plan, backend: Backend, timer: Timer):
        self.plan, self.timer = plan, timer
        self.theta = np.ones(plan.mesh.num_vertices)
        with timer("setup"):
            self.equilibrium = Equilibrium(backend.mechanics(plan.mesh, plan.mechanics), plan,
                                           timer)
        self.steps_done = 0
        self.fields: dict[str, np.ndarray] | None = None

    @property
    def newton_total(self) -> int:
        return self.equilibrium.newton_total

    @property
    def newton_stops(self) -> dict[str, int]:
        """Mechanics solves so far ended by each Newton test (`Equilibrium.stops`)."""
        return dict(self.equilibrium.stops)

    @property
    def mechanics(self):
        """The backend's MechanicsSolver."""
        return self.equilibrium.solver

    def start(self) -> None:
        """The equilibrium without load (a prestretch alone may deform the body)."""
        with self.timer("mechanics"):
            self.equilibrium.account(self.mechanics.solve(self.theta, 0.0))
        self.fields = None

    def step(self, n: int) -> None:
        """Load from the fraction times[n-1] to times[n]."""
        times = self.plan.times
        self.steps_done = n
        self.equilibrium.ramp(self.theta, float(times[n - 1]), float(times[n]))
        self.fields = None

    def at_output(self, n: int) -> None:
        """Nothing to bring up to date: every step ends in equilibrium."""

    def time_steps(self) -> dict:
        """The load steps taken (one per output interval)."""
        dt = float(self.plan.times[1] - self.plan.times[0]) if len(self.plan.times) > 1 else 1.0
        return {"scheme": "load", "accepted": self.steps_done, "rejected": 0,
                "smallest_step": dt}

    def arrays(self) -> dict[str, np.ndarray]:
        """The solver's converged state (checkpoints)."""
        return self.equilibrium.arrays()

    def restore(self, arrays: dict[str, np.ndarray], newton_total: int, step: int) -> None:
        """Continue from `arrays()` taken at plan.times[step]."""
        self.steps_done = step
        self.equilibrium.restore(arrays, newton_total)
        self.fields = None

    def output_fields(self) -> dict[str, np.ndarray]:
        """The vertex fields written at an output (u, J, Je, Jg, sigma, trsig)."""
        if self.fields is None:
            m = self.mechanics.vertex_fields()
            self.fields = {name: m[name] for name in FIELDS}
            self.fields["trsig"] = m["tr_sigma"]
        return self.fields

    def summary_extremes(self) -> dict[str, float]:
        """J and trsig _min/_max of the discrete solution and u_max, the largest displacement
        magnitude at a vertex (mm)."""
        row = {k: v for k, v in self.equilibrium.summary_extremes().items()
               if not k.startswith("theta")}
        row["u_max"] = float(np.linalg.norm(self.output_fields()["u"], axis=1).max())
        return row

    def volume(self) -> float:
        """The deformed volume (mm^3)."""
        return self.equilibrium.volume()
