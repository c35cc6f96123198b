"""solver.linear = "amg" on the DOLFINx backend: PETSc CG/GMRES with GAMG and the rigid-body
near-null space for the mechanics tangent, CG + GAMG for diffusion; serial against the direct
solvers and 2 MPI ranks against one."""

import csv
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("dolfinx")

from netdsl.backends.dolfinx import Diffusion, GrowthMechanics  # noqa: E402
from netdsl.cli import main  # noqa: E402
from netdsl.mechanics import laws  # noqa: E402
from netdsl.meshes import graft_mesh, tube_mesh  # noqa: E402

ROLLERS = {"x0": 0, "y0": 1, "z0": 2}
SCENE = ["models/graft_case1.toml", "--resolution", "coarse", "--set", "time.end=1.0",
         "--set", "time.output_every=0.5", "--set", "parameters.Dc=0.05",   # with diffusion
         "--backend", "dolfinx"]


def u_of(linear_solver, make, loads):
    mech = make(linear_solver)
    for theta, pressure in loads:
        mech.solve(theta, pressure=pressure)
    return mech.vertex_fields()["u"], mech.linear


def test_graft_tangent_by_gamg_cg_keeps_one_preconditioner_and_matches_pardiso():
    mesh = graft_mesh(3, 3, 5)
    x = mesh.points
    shape = 0.3 * np.exp(-(10 / 3) * (x[:, 0] + x[:, 1]) ** 2) * x[:, 2]
    loads = [(1 + s * shape, 0.0) for s in (0.5, 1.0, 2.5)]

    def make(solver):
        return GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="line",
                               rollers=ROLLERS, linear_solver=solver)

    direct, record = u_of("direct", make, loads)
    amg, record = u_of("amg", make, loads)
    assert (record.name, record.iterative, record.setups) == ("gamg-cg", True, 1)
    assert 30 < record.krylov < 150, record.krylov
    np.testing.assert_allclose(amg, direct, rtol=0, atol=1e-8 * np.abs(direct).max())


def test_tube_under_follower_pressure_by_gamg_gmres_matches_pardiso():
    tube = tube_mesh(2, 6, 4)
    shape = np.exp(-tube.points[:, 2] ** 2)
    loads = [(1 + s * shape, 0.016) for s in (0.0, 0.2, 0.4)]

    def make(solver):
        return GrowthMechanics(tube.points, tube.tets, tube.boundaries, growth="area",
                               rollers={**ROLLERS, "z3": 2}, pressure_surface="inner",
                               linear_solver=solver)

    direct, _ = u_of("direct", make, loads)
    amg, record = u_of("amg", make, loads)
    assert record.name == "gamg-gmres" and record.krylov > 0
    np.testing.assert_allclose(amg, direct, rtol=0, atol=1e-8 * np.abs(direct).max())


def test_mixed_formulation_with_an_indefinite_first_tangent_matches_pardiso():
    """Growth from rest makes the first tangent indefinite (compressive prestress): CG stops
    there and GMRES on the same preconditioner takes the solve."""
    law = laws.make_law({"energy": "c1*(I1bar - 3)", "volumetric": "K/2*log(J)^2", "c1": 0.5,
                         "K": 50.0})
    mesh = graft_mesh(2, 2, 3)
    loads = [(1 + s * mesh.points[:, 0] / 0.5, 0.0) for s in (0.02, 0.04)]

    def make(solver):
        return GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, fixed=("z0",), law=law,
                               growth="line", formulation="mixed", linear_solver=solver)

    direct, _ = u_of("direct", make, loads)
    amg, record = u_of("amg", make, loads)
    assert record.name == "gamg-cg"
    np.testing.assert_allclose(amg, direct, rtol=0, atol=1e-8 * np.abs(direct).max())


def test_diffusion_by_cg_gamg_matches_the_factorization_and_conserves_mass():
    mesh = graft_mesh(4, 4, 6)
    x = mesh.points
    c0 = np.stack([np.exp(-20 * x[:, 2] ** 2), x[:, 0], np.ones(len(x))], axis=1)
    out = {}
    for linear in ("direct", "amg", "auto"):
        op = Diffusion(mesh.points, mesh.tets, [1e-2, 0.0, 1e-1], linear=linear)
        c = c0
        for dt in (0.5, 0.5, 0.01):
            c = op.step(c, dt)
        out[op.linear if linear != "auto" else "auto"] = c
    assert op.linear == "direct"                        # auto on 245 vertices
    np.testing.assert_allclose(out["amg"], out["direct"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(op.total(out["amg"]), op.total(c0), rtol=1e-11)
    with pytest.raises(ValueError, match="linear solver must be one of"):
        Diffusion(mesh.points, mesh.tets, [1e-2], linear="cholesky")


def summary(folder):
    with open(folder / "summary.csv") as f:
        return np.array([[float(v) for v in row.values()] for row in csv.DictReader(f)])


def three_runs(scene, folder):
    """Summaries [rows, columns] of `scene` by direct and amg in one process, amg on 2 ranks."""
    for linear in ("direct", "amg"):
        assert main(["simulate", *scene, "--set", f"solver.linear={linear}",
                     "--out", str(folder / linear)]) == 0
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1")
    cmd = ["mpirun", "-n", "2", sys.executable, "-m", "netdsl", "simulate", *scene,
           "--set", "solver.linear=amg", "--out", str(folder / "mpi")]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return [summary(folder / name) for name in ("direct", "amg", "mpi")]


needs_mpirun = pytest.mark.skipif(shutil.which("mpirun") is None and not os.environ.get("CI"),
                                  reason="mpirun not found (in CI this fails instead)")


@pytest.mark.slow
@needs_mpirun
def test_graft_scene_by_amg_on_two_ranks_gives_the_serial_and_the_direct_summary(tmp_path):
    direct, amg, mpi = three_runs(SCENE, tmp_path)
    assert direct.shape == amg.shape == mpi.shape == (3, 18)
    np.testing.assert_allclose(amg, direct, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(mpi, amg, rtol=1e-8, atol=1e-12)


@pytest.mark.slow
@needs_mpirun
def test_two_way_aneurysm_by_gamg_gmres_on_two_ranks_gives_the_serial_summary(tmp_path):
    """Under a follower pressure (GMRES). Two partitions aggregate differently, so Newton
    stops at other iterates: the columns agree to 1e-8 of each column's scale (trsig_min,
    crossing zero, differs by 2e-8 of its own value)."""
    scene = ["models/aneurysm_case2.toml", "--resolution", "coarse", "--set", "time.end=2.0",
             "--set", "time.output_every=0.5", "--backend", "dolfinx"]
    direct, amg, mpi = three_runs(scene, tmp_path)
    assert direct.shape == amg.shape == mpi.shape == (5, 25)
    np.testing.assert_allclose(amg, direct, rtol=1e-6, atol=1e-12)
    assert np.all(np.abs(mpi - amg) <= 1e-8 * np.abs(amg).max(axis=0) + 1e-12)
