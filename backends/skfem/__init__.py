"""scikit-fem backend (default): P2 growth mechanics with numba element kernels
(`mechanics.py`) and P1 diffusion with lumped mass (`diffusion.py`)."""

from __future__ import annotations

from netdsl.backend import FiniteElementBackend

from .diffusion import Diffusion
from .mechanics import GrowthMechanics

__all__ = ["Diffusion", "GrowthMechanics", "SkfemBackend"]


class SkfemBackend(FiniteElementBackend):
    """The `netdsl.backends` entry `skfem`: builds the driver's operators on a TetMesh (every
    dependency is one of netdsl's; chemistry by netdsl's point stepper)."""

    name = "skfem"

    def mechanics(self, mesh, settings) -> GrowthMechanics:
        return GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries,
                               **settings.solver_arguments())

    def diffusion(self, mesh, D, linear="auto") -> Diffusion:
        return Diffusion(mesh.points, mesh.tets, D, linear=linear)
