"""What a time step reads and writes at the vertices: the `StepState` of a scene run."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from netdsl.errors import SolverError

#: the mechanical fields the network and the growth law can read (the rest only at outputs)
COUPLING_FIELDS = ("J", "tr_sigma")


@dataclass
class StepState:
    """c [nv, ns] the solved species; theta [nv] the growth stretch; theta_mech [nv] the theta
    of the last converged mechanics state; k_theta [nv] and phi [nv] (1/year) the band-pass
    factor and the driving of the last growth update; mech_fields the last mechanics solve's
    vertex fields (`netdsl.backend.VERTEX_FIELDS`, at least `COUPLING_FIELDS`; None before
    one)."""

    c: np.ndarray
    theta: np.ndarray
    theta_mech: np.ndarray
    k_theta: np.ndarray
    phi: np.ndarray
    mech_fields: dict[str, np.ndarray] | None = None

    ARRAYS: ClassVar[tuple[str, ...]] = ("c", "theta", "theta_mech", "k_theta", "phi")

    @classmethod
    def initial(cls, c0, nv: int) -> StepState:
        """The state at t = 0: every vertex at the initial values c0 [ns], theta = 1."""
        return cls(np.tile(np.asarray(c0, dtype=np.float64), (nv, 1)), np.ones(nv), np.ones(nv),
                   np.ones(nv), np.zeros(nv))

    def arrays(self) -> dict[str, np.ndarray]:
        """The `ARRAYS` by name (checkpoints)."""
        return {name: getattr(self, name) for name in self.ARRAYS}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Continue from `arrays()` (copies; mech_fields is set by the caller)."""
        for name in self.ARRAYS:
            setattr(self, name, np.array(arrays[name]))

    def grown(self, law, theta1: np.ndarray, dc: np.ndarray, dt: float, t1: float,
              points: np.ndarray) -> None:
        """Record the growth update to theta1 [nv] at t1 (year) over a step of dt for the change
        dc [nv] of the driving species: k_theta and phi; a SolverError naming the time and
        place where theta1 <= 0. (theta itself is the caller's to set.)"""
        self.k_theta = law.k(theta1)
        self.phi = law.gain * dc / dt
        bad = ~(theta1 > 0)
        if bad.any():
            i = int(np.argmax(bad))
            x = points[i]
            raise SolverError(f"growth stretch theta = {theta1[i]:.4g} <= 0 at t = {t1:g} year, "
                              f"vertex {i} (X, Y, Z) = ({x[0]:.4g}, {x[1]:.4g}, {x[2]:.4g}): "
                              f"gain {law.gain:g} times the change of {law.species} shrank the "
                              "tissue to nothing (the growth law does not keep theta > 0)")
