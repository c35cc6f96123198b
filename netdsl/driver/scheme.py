"""What a time scheme steps (`Parts`) and what the stepper asks of it (`TimeScheme`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from netdsl.codegen import CompiledSystem
from netdsl.driver.diffusion import SplitDiffusion
from netdsl.driver.equilibrium import Equilibrium
from netdsl.driver.inputs import InputColumns
from netdsl.driver.state import StepState
from netdsl.driver.timing import Timer
from netdsl.scene.plan import Plan


@dataclass
class Parts:
    """The collaborators of one scene run's time steps: the plan, the compiled network and its
    parameter values p [np], the species' names (c's columns), the state, the input columns,
    the diffusion of the D > 0 species and the mechanics (None without), the timer."""

    plan: Plan
    timer: Timer
    compiled: CompiledSystem
    p: np.ndarray
    names: list[str]
    state: StepState
    inputs: InputColumns
    diffusion: SplitDiffusion | None
    equilibrium: Equilibrium | None

    @property
    def drive(self) -> int | None:
        """c's column of the species that drives growth (None without growth)."""
        law = self.plan.growth
        return None if law is None else self.names.index(law.species)


class TimeScheme(Protocol):
    """One way of stepping the state through the plan's times."""

    def begin(self, t: float) -> None:
        """After the first equilibrium at t (runs with mechanics only)."""

    def step(self, t0: float, t1: float) -> None:
        """Advance the state from t0 to t1 (year), two consecutive plan times."""

    def time_steps(self, steps_done: int) -> dict:
        """Accepted and rejected steps so far and the smallest step (year), for run.json and
        the progress line, after `steps_done` plan times."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The scheme's own history, to continue exactly (checkpoints)."""

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Continue from `arrays()`."""
