"""Accelerated fixed-point iterations x ← g(x): Anderson (type II, the multisecant form
also known in partitioned coupling as interface quasi-Newton with least squares):

    x_{k+1} = g_k − ΔG γ,   γ = argmin ‖W (r_k − ΔR γ)‖₂,   r = g(x) − x,

ΔR, ΔG the columns of differences of successive residuals and images (the last `memory`).
For an affine map it is a Krylov method on the coupled problem, so it converges where the
plain iteration diverges (a contraction factor above 1). Used by the two-way TR-BDF2 step's
repeats (docs/theory.md §8.6), on the mechanical fields at the step's end. And Aitken's Δ²
relaxation (`Aitken`), used by the first-order scheme's two-way iterations on c.
"""

from __future__ import annotations

import numpy as np


class Anderson:
    """Secant columns and the last residual and image of a fixed-point iteration on vectors
    of length n; `memory` ≥ 1 columns are kept. The first iterate is the relaxed image
    x + ω (g(x) − x); `gain` reads the loop's gain from the first two residuals."""

    def __init__(self, memory: int = 3, relaxation: float = 1.0):
        if memory < 1:
            raise ValueError(f"memory must be >= 1, got {memory}")
        self.memory = memory
        self.relaxation = relaxation    # ω of the first iterate, x + ω (g(x) − x)
        self._dr: list[np.ndarray] = []
        self._dg: list[np.ndarray] = []
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._first: tuple[np.ndarray, ...] = ()   # the first two residuals

    def gain(self, weights: np.ndarray) -> float | None:
        """The loop's gain along its first residual r₀, from the first two: for g(x) = x* +
        G (x − x*) with r₀ an eigenvector, r₁ = (1 − ω (1 − G)) r₀ after the relaxed first
        iterate, so G = 1 − (1 − λ)/ω with λ = ⟨W r₁, W r₀⟩ / ‖W r₀‖²; None before two."""
        if len(self._first) < 2:
            return None
        w = np.asarray(weights, float)
        r0, r1 = w * self._first[0], w * self._first[1]
        norm = float(r0 @ r0)
        if not norm > 0:
            return None
        return 1.0 - (1.0 - float(r1 @ r0) / norm) / self.relaxation

    def next(self, x: np.ndarray, g: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Record x and its image g = g(x) [n]; return the next iterate [n]. `weights[n]`
        (≥ 0) scales each residual component to the units of the error it causes (0 leaves a
        component out of the least squares). The first: x + ω (g − x), ω = `relaxation`."""
        x, g = np.asarray(x, float), np.asarray(g, float)
        r = g - x
        if self._last is not None:
            r0, g0 = self._last
            self._dr = (self._dr + [r - r0])[-self.memory:]
            self._dg = (self._dg + [g - g0])[-self.memory:]
        self._last = (r, g)
        if len(self._first) < 2:
            self._first += (r,)
        if len(self._first) == 1:
            return x + self.relaxation * r
        w = np.asarray(weights, float)
        dR = w[:, None] * np.stack(self._dr, axis=1)
        scale = np.linalg.norm(dR, axis=0)
        keep = scale > 0
        if not keep.any():
            return g.copy()
        gamma = np.linalg.lstsq(dR[:, keep] / scale[keep], w * r, rcond=1e-10)[0] / scale[keep]
        return g - np.stack(self._dg, axis=1)[:, keep] @ gamma


class Aitken:
    """Aitken's Δ² relaxation of a fixed-point iteration x ← g(x) (the first-order scheme's
    two-way iterations): x + ω (g(x) − x), ω from the last two residuals r = g(x) − x,
    ω ← clip(−ω ⟨r_old, Δr⟩ / ‖Δr‖², 0.01, 1) (which keeps c ≥ 0); with `adaptive` False
    plain Picard (ω = 1)."""

    def __init__(self, adaptive: bool = True):
        self.adaptive, self.omega = adaptive, 1.0
        self._r_old: np.ndarray | None = None

    def next(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The next iterate from x and its image g = g(x) (any shape)."""
        r = (g - x).ravel()
        if self.adaptive and self._r_old is not None:
            dr = r - self._r_old
            self.omega = float(np.clip(-self.omega * (self._r_old @ dr) / max(dr @ dr, 1e-300),
                                       0.01, 1.0))
        self._r_old = r
        return x + self.omega * (g - x)


def relative_change(x: np.ndarray, g: np.ndarray) -> float:
    """max|g − x| / max|g|: a fixed-point iteration's convergence measure."""
    return np.max(np.abs((g - x).ravel())) / max(np.max(np.abs(g)), 1e-300)
