"""Cases run both serially (by the test) and under `mpirun -n 2 python mpi_case.py OUT.npz`.

Rank 0 writes the results (volumes, vertex fields, checkpoint state, diffused concentrations,
a reaction step, all in input vertex order) to OUT.npz.
"""

from __future__ import annotations

import sys
from dataclasses import replace

import h5py  # noqa: F401  (before dolfinx)
import numpy as np
from mpi4py import MPI

from netdsl.backends.dolfinx import Diffusion, GrowthMechanics, Reactions
from netdsl.errors import SolverError
from netdsl.meshes import graft_mesh, tube_mesh
from netdsl.language.parser import parse_network


CHAIN = "species U [prescribed = X]\nspecies V, W\nU => V\nV & !U => W\nV -> @ 1\nW -> @ 1\n"


def run_cases() -> dict[str, np.ndarray]:
    out = {}
    graft = graft_mesh(3, 3, 5)
    x = graft.points
    theta = 1 + 0.3 * np.exp(-(10 / 3) * (x[:, 0] + x[:, 1]) ** 2) * x[:, 2]
    mech = GrowthMechanics(graft.points, graft.tets, graft.boundaries, growth="line",
                           rollers={"x0": 0, "y0": 1, "z0": 2})
    mech.solve(theta)
    out["graft_volume"] = np.array(mech.volume())
    out.update({f"graft_{k}": v for k, v in mech.vertex_fields().items()})
    out.update({f"graft_state_{k}": v for k, v in mech.state().items()})

    tube = tube_mesh(2, 6, 4)
    mech = GrowthMechanics(tube.points, tube.tets, tube.boundaries, growth="area",
                           rollers={"x0": 0, "y0": 1, "z0": 2, "z3": 2},
                           pressure_surface="inner")
    mech.solve(1 + 0.2 * np.exp(-tube.points[:, 2] ** 2), pressure=0.016)
    out["tube_volume"] = np.array(mech.volume())
    out.update({f"tube_{k}": v for k, v in mech.vertex_fields().items()})
    out.update(_path_cases(tube))

    op = Diffusion(graft.points, graft.tets, [1e-2, 0.0, 1e-1])
    c = np.stack([theta, x[:, 0], x[:, 2] ** 2], axis=1)
    for _ in range(3):
        c = op.step(c, 0.5)
    out["diffusion_c"], out["diffusion_total"] = c, op.total(c)

    system = parse_network(CHAIN, file="chain.net").to_ode_system()
    react = Reactions(graft.points, graft.tets, system)
    fields = np.stack([x[:, 0], x[:, 0]], axis=1)            # inputs X and U = X (prescribed)
    c = np.zeros((len(x), 2))
    for dt in (0.01, 1.0):
        c = react.step(c, fields, system.param_values, dt)
    out["reactions_c"] = c
    return out


def _path_cases(tube) -> dict[str, np.ndarray]:
    """The predictor along the load and the growth path, a checkpoint restored into a new
    solver, its extremes, and a failed solve that restores the last converged state."""
    kw = dict(growth="area", rollers={"x0": 0, "y0": 1, "z0": 2, "z3": 2},
              pressure_surface="inner")
    shape = np.exp(-tube.points[:, 2] ** 2)
    mech = GrowthMechanics(tube.points, tube.tets, tube.boundaries, **kw)
    for p in (0.004, 0.008, 0.012):
        mech.solve(np.ones(len(shape)), pressure=p)
    for s in (0.1, 0.2, 0.3):
        mech.solve(1 + s * shape, pressure=0.012)
    fresh = GrowthMechanics(tube.points, tube.tets, tube.boundaries, **kw)
    fresh.restore(mech.state())
    fresh.solve(1 + 0.4 * shape, pressure=0.012)
    out = {"path_u": fresh.vertex_fields()["u"],
           "path_extremes": np.array(list(fresh.extremes().values()))}
    fresh.newton_options = replace(fresh.newton_options, max_iterations=1)
    try:
        fresh.solve(1 + 2.0 * shape, pressure=0.012)
    except SolverError:
        out["path_restored_u"] = fresh.vertex_fields()["u"]
    return out


if __name__ == "__main__":
    results = run_cases()
    if MPI.COMM_WORLD.rank == 0:
        np.savez(sys.argv[1], **results)
