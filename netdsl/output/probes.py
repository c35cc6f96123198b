"""Point probes (`[output] probes`): the displacement, Cauchy stress and Green-Lagrange strain
of the discrete solution at named reference points, one row per probe and output time in
``probes.csv``.

The backend interpolates u, F = I + ∇u and θ at the points from its own basis functions
(`MechanicsSolver.at_points`); the stress follows here from F by the compiled law kernels
(`netdsl.mechanics.material.compiled_law`) with the growth, fibre and prestretch kinematics
(`netdsl.mechanics.kinematics`) at each point, the same for every backend. In the mixed
formulation the law's `energy` part gives the pointwise stress and the containing element's
pressure p_e (from the backend) its volumetric part: σ = P_energy Fᵀ / J + p_e I.
"""

from __future__ import annotations

import numpy as np

from netdsl.backend import MechanicsSettings
from netdsl.mechanics.kinematics import make_kinematics
from netdsl.mechanics.material import compiled_law
from netdsl.mechanics.solver import voigt

VOIGT_NAMES = ("xx", "yy", "zz", "yz", "xz", "xy")
PROBE_COLUMNS = ["t", "probe", "X", "Y", "Z", "ux", "uy", "uz",
                 *(f"sigma_{c}" for c in VOIGT_NAMES), *(f"E_{c}" for c in VOIGT_NAMES)]
"""probes.csv: output time, probe name, reference point (mm), displacement (mm), Cauchy
stress (MPa) and Green-Lagrange strain (of F = I + ∇u), Voigt order."""
KINEMATIC_KEYS = ("growth", "direction", "c1", "K", "law", "fibres", "prestretch")


def cauchy_stress(kinematics, X: np.ndarray, F: np.ndarray, theta: np.ndarray,
                  pressure: np.ndarray | None = None) -> np.ndarray:
    """σ [np, 3, 3] (MPa) of the strain energy at deformation gradients F [np, 3, 3] (total,
    from the reference configuration), growth stretch theta [np] at reference points X [np, 3]
    (mm): Fg and the fibres from the kinematics there, P from the compiled law, σ = P Fᵀ / J;
    with the element pressures `pressure` [np] (MPa, the mixed formulation) P is that of the
    law's energy part and σ gains p_e I."""
    law = kinematics.law if pressure is None else kinematics.law.energy_part
    kernels = compiled_law(law)
    grow = kernels[f"growth_{kinematics.growth}"]
    n, a0, b0, Gp = kinematics.natural_directions(np.asarray(X, float))
    m = len(X)
    G, Jg, a, b = np.empty((m, 3, 3)), np.empty(m), np.empty((m, 3)), np.empty((m, 3))
    for k in range(m):
        Jg[k] = grow(float(theta[k]), n[k], a0[k], b0[k], G[k], a[k], b[k])
    kinematics.prestretched(Gp, G, Jg)
    p = np.asarray(law.values, float)
    sigma, P, A = np.empty((m, 3, 3)), np.empty((3, 3)), np.empty((3, 3, 3, 3))
    for k in range(m):
        kernels["stress_tangent"](np.ascontiguousarray(F[k]), G[k], Jg[k], p, a[k], b[k], P, A)
        sigma[k] = P @ F[k].T / np.linalg.det(F[k])
    if pressure is not None:
        sigma += np.asarray(pressure, float)[:, None, None] * np.eye(3)
    return sigma


class Probes:
    """The named reference points of a run (name -> [X, Y, Z] mm) and the kinematics of its
    mechanics settings; `rows` gives their probes.csv rows at one output time."""

    def __init__(self, points: dict[str, tuple], settings: MechanicsSettings):
        self.names = list(points)
        self.X = np.array([points[n] for n in self.names], float).reshape(-1, 3)
        args = settings.solver_arguments()
        self.kinematics = make_kinematics(**{k: args[k] for k in KINEMATIC_KEYS if k in args})
        self.mixed = args.get("formulation") == "mixed"

    def rows(self, t: float, mechanics) -> list[dict]:
        """One row per probe (PROBE_COLUMNS) from the MechanicsSolver's current state."""
        at = mechanics.at_points(self.X)
        F = np.asarray(at["F"], float)
        sigma = voigt(cauchy_stress(self.kinematics, self.X, F, at["theta"],
                                    at["pressure"] if self.mixed else None))
        E = voigt(0.5 * (np.einsum("mki,mkj->mij", F, F) - np.eye(3)))
        values = np.hstack([self.X, at["u"], sigma, E])
        return [{"t": float(t), "probe": name, **dict(zip(PROBE_COLUMNS[2:], map(float, row)))}
                for name, row in zip(self.names, values)]
