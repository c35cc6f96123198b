"""The paper's first-order scheme (time.scheme = "euler"; docs/theory.md §8).

Per time step (Lie splitting, all implicit in time):
1. inputs at the vertices: X, Y, Z, t, the mechanical fields from the latest mechanics solve
   (staggered), prescribed species from their expressions;
2. reactions: one backward-Euler step of every solved species at every vertex (the backend's
   reaction operator if it has one, else netdsl's point stepper on the compiled kernels);
3. diffusion of the D > 0 species only: (M_L + dt D K) c1 = M_L c* (backend operator);
4. growth: theta from the change of the driving species (`GrowthLawProtocol.advance`, the
   law's own rule); theta <= 0 stops the run with the time and place;
5. mechanics: every step when two-way coupled (with optional fixed-point iterations of 1-4),
   otherwise only when the stepper asks (output times).
"""

from __future__ import annotations

import numpy as np

from netdsl.backend import ReactionSolver
from netdsl.chemistry.stepper import step_points
from netdsl.driver.acceleration import Aitken, relative_change
from netdsl.driver.scheme import Parts
from netdsl.errors import SolverError


class Euler:
    """Backward-Euler steps of the plan's times; `reactions`: the backend's reaction operator
    (None: netdsl's point stepper)."""

    def __init__(self, parts: Parts, reactions: ReactionSolver | None):
        self.parts, self.reactions = parts, reactions
        plan = parts.plan
        self.dt = float(plan.times[1] - plan.times[0])
        fp = plan.fixed_point
        self.iterations = fp.iterations if plan.coupling == "two-way" else 1

    def begin(self, t: float) -> None:
        """Nothing to record: each step uses the latest mechanics only."""

    def chemistry(self, c0: np.ndarray, t1: float, dt: float) -> np.ndarray:
        """c [nv, ns] at t1 (year) from c0 one step of dt earlier, with the inputs of the
        current theta and mechanics: the reactions, then the diffusion (Lie splitting)."""
        parts = self.parts
        with parts.timer("chemistry"):
            columns = parts.inputs.fill(t1, parts.state.theta, parts.state.mech_fields)
            if self.reactions is not None:
                c1 = self.reactions.step(c0, columns, parts.p, dt)
            else:
                c1 = step_points(parts.compiled, c0, columns, parts.p, dt)
        if parts.diffusion is not None:
            c1 = parts.diffusion.lie(c1, dt)
        return c1

    def step(self, t0: float, t1: float) -> None:
        """Advance from t0 to t1.

        One-way, or two-way with one iteration: the plain stagger (chemistry with the stress of
        the previous step, then θ, then mechanics). Two-way with more iterations: a fixed point
        c = G(c) of chemistry ∘ stress(θ(c)) over the step, relaxed by Aitken's Δ² rule
        (`Aitken`) or plain Picard; converged when max|G(c) − c| ≤ tolerance·max|G(c)|.
        """
        parts, state = self.parts, self.parts.state
        plan, dt = parts.plan, t1 - t0
        c0, theta0 = state.c, state.theta
        iterations, tolerance = self.iterations, plan.fixed_point.tolerance
        relax = Aitken(plan.fixed_point.relaxation == "aitken")
        c, converged = None, iterations == 1
        for k in range(iterations + 1):
            g = self.chemistry(c0, t1, dt)
            if c is None:
                c = g
            elif (change := relative_change(c, g)) < tolerance:
                c, converged = g, True
            elif k == iterations:
                raise SolverError(
                    f"the two-way fixed-point iteration did not converge at t = {t1:g} "
                    f"year: relative change {change:.3g} after {iterations} iterations "
                    f"(coupling.tolerance {tolerance:g}); reduce time.dt or the stress "
                    "sensitivity")
            else:
                c = relax.next(c, g)
            self._grow(theta0, c0, c, t1, dt)
            if plan.mechanics_every_step:
                parts.equilibrium.solve(state, t1, revision=k > 0)
            if converged:
                break
        state.c = c

    def _grow(self, theta0: np.ndarray, c0: np.ndarray, c1: np.ndarray, t1: float,
              dt: float) -> None:
        """state.theta at t1 from theta0 by the law's own rule for the change c0 → c1."""
        law, state = self.parts.plan.growth, self.parts.state
        if law is None:
            return
        s = self.parts.drive
        dc = c1[:, s] - c0[:, s]
        theta1 = law.advance(theta0, dc, dt=dt, c=c1[:, s], fields=state.mech_fields)
        state.grown(law, theta1, dc, dt, t1, self.parts.plan.mesh.points)
        state.theta = theta1

    def time_steps(self, steps_done: int) -> dict:
        return {"scheme": "euler", "accepted": steps_done, "rejected": 0,
                "smallest_step": self.dt}

    def arrays(self) -> dict[str, np.ndarray]:
        return {}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Nothing to restore beyond the state."""
