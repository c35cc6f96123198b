"""scikit-fem backend: P2 growth mechanics with numba element kernels (see mechanics.py)."""

from .mechanics import GrowthMechanics

__all__ = ["GrowthMechanics"]
