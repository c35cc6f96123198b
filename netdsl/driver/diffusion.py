"""Diffusion of the D > 0 species, split from the vertex chemistry (docs/theory.md §8.6).

The backend's operator takes backward-Euler steps (M_L + dt D K) c1 = M_L c* of the diffusing
columns. The first-order scheme composes it after the chemistry (Lie splitting, `lie`);
TR-BDF2 puts half a step of extrapolated backward Euler (second order) on each side of its
chemistry step (Strang splitting, `extrapolated`), and estimates the splitting's error by the
other composition (`swapped`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from netdsl.driver.timing import Timer


class SplitDiffusion:
    """The diffusing columns `columns` of c [nv, ns] and the backend's `DiffusionSolver`."""

    def __init__(self, operator, columns: list[int], timer: Timer):
        self.operator, self.columns, self.timer = operator, columns, timer

    @classmethod
    def build(cls, plan, names: list[str], backend, timer: Timer) -> SplitDiffusion | None:
        """The plan's diffusing species' operator, or None when none diffuses."""
        if not plan.diffusing:
            return None
        system = plan.system
        D = np.array([system.diffusivity[names.index(n)] for n in plan.diffusing])
        with timer("setup"):
            operator = backend.diffusion(plan.mesh, D, plan.linear)
        return cls(operator, [names.index(n) for n in plan.diffusing], timer)

    def lie(self, c: np.ndarray, dt: float) -> np.ndarray:
        """One backward-Euler step of dt (year) of the diffusing columns of c, in place."""
        with self.timer("diffusion"):
            c[:, self.columns] = self.operator.step(c[:, self.columns], dt)
        return c

    def extrapolated(self, c: np.ndarray, tau: float) -> np.ndarray:
        """c after tau (year) of diffusion by extrapolated backward Euler, 2·BE(tau/2)² −
        BE(tau) (second order, L-stable, conserves each species' total like BE itself); a
        copy. Strang splitting's half step is tau = h/2."""
        x = c[:, self.columns]
        with self.timer("diffusion"):
            two = self.operator.step(self.operator.step(x, tau / 2), tau / 2)
            one = self.operator.step(x, tau)
        out = c.copy()
        out[:, self.columns] = 2.0 * two - one
        return out

    def swapped(self, c: np.ndarray, t: float, h: float,
                chemistry: Callable[[np.ndarray, float, float], np.ndarray]) -> np.ndarray:
        """The step of h (year) from c at t by the other Strang composition: chemistry over
        h/2 (`chemistry(c, start, tau)`), diffusion over h, chemistry over h/2. Both
        compositions are second order with different error constants, so their difference
        estimates the splitting error (O(h³))."""
        half = h / 2
        for k, start in enumerate((t, t + half)):
            c = chemistry(c, start, half)
            if k == 0:
                c = self.extrapolated(c, h)
        return c
