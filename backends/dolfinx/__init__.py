"""Optional DOLFINx backend: P2 (or P1) growth mechanics (`mechanics.py`), P1 diffusion with lumped
mass (`diffusion.py`), same API as the scikit-fem backend, and the reactions assembled from the
network printed into UFL (`reactions.py`). Tested with DOLFINx 0.5.2 from
Debian (scripts/setup_dolfinx.sh); every version difference lives in `compat.py`.

Import h5py (or meshio) before this package: a registry h5py and Debian's DOLFINx link
different HDF5 libraries, and the other import order fails.
"""

from __future__ import annotations

from netdsl.backend import BackendUnavailable, FiniteElementBackend

from . import compat
from .diffusion import Diffusion
from .mechanics import GrowthMechanics
from .reactions import Reactions

__all__ = ["Diffusion", "DolfinxBackend", "GrowthMechanics", "Reactions"]


class DolfinxBackend(FiniteElementBackend):
    """The `netdsl.backends` entry `dolfinx`: builds the driver's operators on a TetMesh."""

    name = "dolfinx"

    @property
    def is_root(self) -> bool:
        """True on MPI rank 0, the rank that writes output files."""
        from mpi4py import MPI
        return MPI.COMM_WORLD.rank == 0

    def check(self) -> None:
        """Raise BackendUnavailable for a DOLFINx older than 0.5, the oldest this supports."""
        if compat.VERSION < (0, 5):
            raise BackendUnavailable(f"DOLFINx {'.'.join(map(str, compat.VERSION))} is too old; "
                                     "netdsl's DOLFINx backend needs 0.5 or newer")

    def mechanics(self, mesh, settings) -> GrowthMechanics:
        return GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries,
                               **settings.solver_arguments())

    def diffusion(self, mesh, D, linear="auto") -> Diffusion:
        return Diffusion(mesh.points, mesh.tets, D, linear=linear)

    def reactions(self, mesh, system) -> Reactions:
        return Reactions(mesh.points, mesh.tets, system)
