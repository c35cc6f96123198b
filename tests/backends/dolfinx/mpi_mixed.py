"""A mixed-formulation case run both serially (by the test) and under
`mpirun -n 2 python mpi_mixed.py OUT.npz`: a nearly incompressible block (K = 100 c1) fixed at
its base, bent by a growth gradient and pushed by a follower pressure on one side. Rank 0
writes the vertex fields, the volume, the extremes and the Newton iterations to OUT.npz."""

from __future__ import annotations

import sys

import h5py  # noqa: F401  (before dolfinx)
import numpy as np
from mpi4py import MPI

from netdsl.backends.dolfinx import GrowthMechanics
from netdsl.mechanics import laws
from netdsl.meshes import graft_mesh

LAW = laws.make_law({"energy": "c1*(I1bar - 3)", "volumetric": "K/2*log(J)^2", "c1": 0.5,
                     "K": 50.0})


def run_case(comm=MPI.COMM_WORLD) -> dict[str, np.ndarray]:
    mesh = graft_mesh(2, 2, 3)
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, fixed=("z0",),
                           pressure_surface="x1", law=LAW, growth="line", comm=comm,
                           formulation="mixed")
    iterations = []
    for s in (0.02, 0.04):
        theta = 1 + s * mesh.points[:, 0] / 0.5
        iterations.append(mech.solve(theta, pressure=0.0005 * s / 0.04).iterations)
    out = {f"mixed_{k}": v for k, v in mech.vertex_fields().items()}
    out["mixed_volume"] = np.array(mech.volume())
    out["mixed_extremes"] = np.array(list(mech.extremes().values()))
    out["mixed_iterations"] = np.array(iterations)
    return out


if __name__ == "__main__":
    results = run_case()
    if MPI.COMM_WORLD.rank == 0:
        np.savez(sys.argv[1], **results)
