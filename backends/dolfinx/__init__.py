"""Optional DOLFINx backend (tested with DOLFINx 0.5.2 from Debian; see compat.py).

Import h5py (or meshio) before this package: a registry h5py and Debian's DOLFINx link
different HDF5 libraries, and the other import order fails.
"""

from .diffusion import Diffusion
from .mechanics import GrowthMechanics

__all__ = ["Diffusion", "GrowthMechanics"]
