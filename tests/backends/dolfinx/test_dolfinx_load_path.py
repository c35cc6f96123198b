"""Mechanics alone on DOLFINx: the box under a follower pressure has the neo-Hookean uniaxial
answer (tests/driver/test_load_path.py), as on scikit-fem, in one process and on 2 MPI ranks
(probes evaluated by the rank owning their cell)."""

import os
import subprocess
import sys

import pytest

pytest.importorskip("dolfinx")

from tests.driver.test_load_path import SCENE, check_uniaxial, run  # noqa: E402


@pytest.mark.parametrize("order", [1, 2])
def test_box_under_follower_pressure_on_dolfinx(tmp_path, order):
    check_uniaxial(run(tmp_path, backend="dolfinx", order=order))


def test_box_under_follower_pressure_on_two_mpi_ranks(tmp_path):
    scene = tmp_path / "box.toml"
    scene.write_text(SCENE.format(order=2))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    out = tmp_path / "mpi"
    cmd = ["mpirun", "-n", "2", sys.executable, "-m", "netdsl", "simulate", str(scene),
           "--backend", "dolfinx", "--out", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    check_uniaxial(out)
