"""scikit-fem backend (default): P2 growth mechanics with numba element kernels
(`mechanics.py`) and P1 diffusion with lumped mass (`diffusion.py`)."""

from __future__ import annotations

from .diffusion import Diffusion
from .mechanics import GrowthMechanics

__all__ = ["Diffusion", "GrowthMechanics", "SkfemBackend"]


class SkfemBackend:
    """The `netdsl.backends` entry `skfem`: builds the driver's operators on a TetMesh."""

    name = "skfem"

    def check(self) -> None:
        """Everything this backend needs is a hard dependency of netdsl."""

    def mechanics(self, mesh, settings) -> GrowthMechanics:
        return GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries,
                               **settings.solver_arguments())

    def diffusion(self, mesh, D) -> Diffusion:
        return Diffusion(mesh.points, mesh.tets, D)
