"""The network's input columns at the vertices (`OdeSystem.inputs`), filled for a time step."""

from __future__ import annotations

import numpy as np

from netdsl.codegen import CompiledSystem
from netdsl.driver.state import COUPLING_FIELDS
from netdsl.network.odesystem import COORDINATES, OdeSystem


class InputColumns:
    """The input columns [nv, nf]: the coordinates X, Y, Z (mm), t (year), theta, the
    coupling's mechanical fields and the prescribed species (evaluated from the others).
    `columns` holds the last ones filled (the prescribed output fields read them)."""

    def __init__(self, system: OdeSystem, compiled: CompiledSystem, points: np.ndarray,
                 p: np.ndarray, prescribed: list[str]):
        self.system, self.compiled, self.p = system, compiled, p
        self.prescribed = prescribed
        self.columns = np.zeros((len(points), len(system.inputs)))
        for j, s in enumerate(system.inputs):
            if s.name in COORDINATES:
                self.columns[:, j] = points[:, COORDINATES.index(s.name)]
            elif s.name in ("J", "theta"):
                self.columns[:, j] = 1.0

    def fill(self, t: float, theta: np.ndarray, mech_fields: dict | None) -> np.ndarray:
        """The columns at time t (year) for theta [nv] and the mechanical fields (None: those
        filled last, J = 1 and tr_sigma = 0 before any)."""
        for j, s in enumerate(self.system.inputs):
            name = s.name
            if name == "t":
                self.columns[:, j] = t
            elif name == "theta":
                self.columns[:, j] = theta
            elif name in COUPLING_FIELDS and mech_fields is not None:
                self.columns[:, j] = mech_fields[name]
        if self.prescribed:
            self.columns = self.compiled.prescribe(self.columns, self.p)
        return self.columns

    def prescribed_fields(self) -> dict[str, np.ndarray]:
        """Copies of the prescribed species' columns [nv] as filled last, by name."""
        return {s.name: self.columns[:, j].copy() for j, s in enumerate(self.system.inputs)
                if s.name in self.prescribed}
