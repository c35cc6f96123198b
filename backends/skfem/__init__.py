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
        return GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth=settings.growth,
                               direction=settings.direction, c1=settings.c1, K=settings.K,
                               rollers=settings.rollers, fixed=settings.fixed,
                               pressure_surface=settings.pressure_surface,
                               rtol=settings.newton_rtol,
                               max_iterations=settings.newton_max_iterations)

    def diffusion(self, mesh, D) -> Diffusion:
        return Diffusion(mesh.points, mesh.tets, D)
