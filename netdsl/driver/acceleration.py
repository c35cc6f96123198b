"""Anderson acceleration of a fixed-point iteration x ← g(x) (type II, the multisecant form
also known in partitioned coupling as interface quasi-Newton with least squares):

    x_{k+1} = g_k − ΔG γ,   γ = argmin ‖W (r_k − ΔR γ)‖₂,   r = g(x) − x,

ΔR, ΔG the columns of differences of successive residuals and images (the last `memory`).
For an affine map it is a Krylov method on the coupled problem, so it converges where the
plain iteration diverges (a contraction factor above 1). Used by the two-way TR-BDF2 step's
repeats (docs/theory.md §8.6), on the mechanical fields at the step's end.
"""

from __future__ import annotations

import numpy as np


class Anderson:
    """Secant columns and the last residual and image of a fixed-point iteration on vectors
    of length n; `memory` ≥ 1 columns are kept."""

    def __init__(self, memory: int = 3):
        if memory < 1:
            raise ValueError(f"memory must be >= 1, got {memory}")
        self.memory = memory
        self._dr: list[np.ndarray] = []
        self._dg: list[np.ndarray] = []
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def next(self, x: np.ndarray, g: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Record x and its image g = g(x) [n]; return the next iterate [n]. `weights[n]`
        (≥ 0) scales each residual component to the units of the error it causes (0 leaves a
        component out of the least squares). g itself while no column is known."""
        x, g = np.asarray(x, float), np.asarray(g, float)
        r = g - x
        if self._last is not None:
            r0, g0 = self._last
            self._dr = (self._dr + [r - r0])[-self.memory:]
            self._dg = (self._dg + [g - g0])[-self.memory:]
        self._last = (r, g)
        if not self._dr:
            return g.copy()
        w = np.asarray(weights, float)
        dR = w[:, None] * np.stack(self._dr, axis=1)
        scale = np.linalg.norm(dR, axis=0)
        keep = scale > 0
        if not keep.any():
            return g.copy()
        gamma = np.linalg.lstsq(dR[:, keep] / scale[keep], w * r, rcond=1e-10)[0] / scale[keep]
        return g - np.stack(self._dg, axis=1)[:, keep] @ gamma
