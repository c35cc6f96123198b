import csv
import os
import subprocess
import sys
import textwrap

import h5py
import meshio
import numpy as np
import pytest

from netdsl.errors import NetdslError
from netdsl.meshes import TUBE_LENGTH, TUBE_R_INNER, TUBE_R_OUTER, builtin_mesh, tube_mesh
from netdsl.output.tube import inner_radius_at_z0, thickness_vs_z, write_thickness_csv
from netdsl.output.writers import (
    SummaryWriter, TimeSeriesWriter, atomic_write_text, summary_columns, summary_row,
)
from tests.output.vtk_xdmf import read_xdmf


@pytest.fixture(scope="module")
def graft():
    return builtin_mesh("graft", "coarse")


def step_fields(mesh, k):
    nv = mesh.num_vertices
    voigt = np.column_stack([np.full(nv, c + k) for c in range(6)])  # xx yy zz yz xz xy
    return {"u": mesh.points * 0.1 * k, "J": np.full(nv, 1.0 + k), "sigma": voigt}


def full_tensor(voigt):
    xx, yy, zz, yz, xz, xy = voigt.T
    return np.stack([xx, xy, xz, xy, yy, yz, xz, yz, zz], axis=1)


def read_series(path):
    with meshio.xdmf.TimeSeriesReader(path) as r:
        points, cells = r.read_points_cells()
        steps = [r.read_data(k)[:2] for k in range(r.num_steps)]
    return points, cells, steps


def test_atomic_write_text(tmp_path):
    path = tmp_path / "a.txt"
    atomic_write_text(path, "one")
    atomic_write_text(path, "two\n")
    assert path.read_text() == "two\n"
    assert os.listdir(tmp_path) == ["a.txt"]  # no temporary left behind


def test_time_series_roundtrip(tmp_path, graft):
    times = [0.0, 0.5, 1.0]
    with TimeSeriesWriter(tmp_path / "out", graft, name="graft") as w:
        for k, t in enumerate(times):
            w.write(t, step_fields(graft, k))
        assert w.times == times
    points, cells, steps = read_series(tmp_path / "out" / "graft.xdmf")
    assert np.array_equal(points, graft.points)
    assert cells[0].type == "tetra" and np.array_equal(cells[0].data, graft.tets)
    assert [t for t, _ in steps] == times
    for k, (_, data) in enumerate(steps):
        expected = step_fields(graft, k)
        assert np.array_equal(data["u"], expected["u"])
        assert np.array_equal(data["J"], expected["J"])
        assert np.array_equal(data["sigma"], full_tensor(expected["sigma"]))
    with h5py.File(tmp_path / "out" / "graft.h5", "r") as f:
        assert np.array_equal(f["mesh/topology"][()], graft.tets)
        assert f["step_00002/sigma"].shape == (graft.num_vertices, 9)


def test_time_series_field_shapes(tmp_path, graft):
    nv = graft.num_vertices
    with TimeSeriesWriter(tmp_path, graft) as w:
        F = np.tile(np.arange(9.0).reshape(3, 3), (nv, 1, 1))
        w.write(1.0, {"F": F, "c": np.ones((nv, 1))})
        with pytest.raises(ValueError):
            w.write(2.0, {"bad": np.ones((nv, 4))})
        with pytest.raises(ValueError):
            w.write(2.0, {"short": np.ones(nv - 1)})
        with pytest.raises(ValueError):
            w.write(1.0, {"c": np.ones(nv)})  # time not increasing
        with pytest.raises(ValueError):
            w.write(2.0, {"a/b": np.ones(nv)})
    _, _, steps = read_series(tmp_path / "fields.xdmf")
    assert len(steps) == 1  # failed writes leave nothing listed
    assert np.array_equal(steps[0][1]["F"], F.reshape(nv, 9))
    assert steps[0][1]["c"].shape == (nv,)
    with pytest.raises(RuntimeError):
        w.write(3.0, {})


def test_time_series_survives_kill(tmp_path, graft):
    """A process killed after 2 writes, without close, leaves 2 readable steps."""
    script = textwrap.dedent(f"""
        import os, signal
        import numpy as np
        from netdsl.meshes import builtin_mesh
        from netdsl.output.writers import TimeSeriesWriter
        m = builtin_mesh("graft", "coarse")
        w = TimeSeriesWriter({str(tmp_path)!r}, m)
        for k in range(2):
            w.write(0.5 * k, {{"J": np.full(m.num_vertices, 1.0 + k), "u": m.points * k}})
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, env=env)
    assert proc.returncode == -9, proc.stderr.decode()
    points, _, steps = read_series(tmp_path / "fields.xdmf")
    assert [t for t, _ in steps] == [0.0, 0.5]
    assert np.array_equal(steps[1][1]["J"], np.full(graft.num_vertices, 2.0))
    assert np.array_equal(steps[1][1]["u"], graft.points)
    with h5py.File(tmp_path / "fields.h5", "r") as f:
        assert sorted(f) == ["mesh", "step_00000", "step_00001"]


def test_time_series_vtk_xdmf_reader(tmp_path, graft):
    """VTK's XDMF reader (ParaView's "Xdmf Reader") sees times, tets, vectors and tensors."""

    with TimeSeriesWriter(tmp_path, graft) as w:
        for k in range(3):
            w.write(0.5 * k, step_fields(graft, k))
    times, grid = read_xdmf(tmp_path / "fields.xdmf", 1.0)
    assert times == (0.0, 0.5, 1.0)
    assert (grid.GetNumberOfPoints(), grid.GetNumberOfCells()) == (graft.num_vertices,
                                                                    graft.num_tets)
    assert grid.GetCellType(0) == 10  # VTK_TETRA
    pd = grid.GetPointData()
    assert pd.GetVectors().GetName() == "u" and pd.GetTensors().GetName() == "sigma"
    expected = full_tensor(step_fields(graft, 2)["sigma"])[0]
    assert np.array_equal(pd.GetArray("sigma").GetTuple(0), expected)


def test_summary_writer(tmp_path):
    path = tmp_path / "summary.csv"
    w = SummaryWriter(path, ["t", "a"])
    w.write({"t": 0.0, "a": 1.5})
    rows = list(csv.reader(open(path)))  # readable before close
    assert rows == [["t", "a"], ["0.0", "1.5"]]
    with pytest.raises(ValueError):
        w.write({"t": 1.0})
    with pytest.raises(ValueError):
        w.write({"t": 1.0, "a": 2.0, "b": 3.0})
    w.write({"a": 2.0, "t": 0.5})
    w.close()
    assert list(csv.reader(open(path)))[1:] == [["0.0", "1.5"], ["0.5", "2.0"]]
    with pytest.raises(ValueError):
        SummaryWriter(tmp_path / "dup.csv", ["t", "t"])


def test_summary_row(tmp_path, graft):
    nv = graft.num_vertices
    z = graft.points[:, 2]
    fields = {"J": 1 + z, "theta": 1 + 2 * z, "trsig": -z, "A": z**2, "C": np.ones(nv)}
    weights = graft.lumped_vertex_volumes()
    row = summary_row(2.0, fields, 0.3, ["A", "C"], extra={"inner_radius_z0": 0.51},
                      weights=weights)
    assert list(row) == summary_columns(["A", "C"], ["inner_radius_z0"])
    assert row["t"] == 2.0 and row["volume"] == 0.3 and row["inner_radius_z0"] == 0.51
    assert (row["J_min"], row["J_max"]) == (1.0, 2.0)
    assert (row["theta_min"], row["theta_max"]) == (1.0, 3.0)
    assert (row["trsig_min"], row["trsig_max"]) == (-1.0, 0.0)
    # lumped P1 weights integrate linear fields exactly: mean of 1 + z over [0, 1] is 1.5
    assert row["J_mean"] == pytest.approx(1.5, rel=1e-12)
    assert row["C_mean"] == pytest.approx(1.0)
    assert summary_row(0, fields, 0.3, ["A"])["A_mean"] == pytest.approx(np.mean(z**2))
    with pytest.raises(KeyError):
        summary_row(0, fields, 0.3, ["B"])
    with SummaryWriter(tmp_path / "s.csv", summary_columns(["A", "C"], ["inner_radius_z0"])) as w:
        w.write(row)


def radial_field(mesh, ur, uz=None):
    """Displacement ur(r, z) r_hat + uz(z) z_hat on the reference points."""
    x, y, z = mesh.points.T
    r = np.hypot(x, y)
    u = np.zeros_like(mesh.points)
    u[:, 0], u[:, 1] = ur(r, z) * x / r, ur(r, z) * y / r
    if uz is not None:
        u[:, 2] = uz(z)
    return u


@pytest.mark.parametrize("bias", [None, "center"])
def test_tube_uniform_expansion(bias):
    m = tube_mesh(2, 6, 10, bias=bias)
    a = 0.07
    u = radial_field(m, lambda r, z: np.full_like(r, a))
    z, h = thickness_vs_z(m, u)
    assert np.allclose(z, np.unique(m.points[:, 2]))
    assert np.allclose(h, TUBE_R_OUTER - TUBE_R_INNER, rtol=1e-12)
    assert inner_radius_at_z0(m, u) == pytest.approx(TUBE_R_INNER + a, rel=1e-12)
    assert inner_radius_at_z0(m, np.zeros_like(u)) == pytest.approx(TUBE_R_INNER, rel=1e-14)


def test_tube_linear_thickening(tmp_path):
    m = tube_mesh(3, 8, 12)
    b, c = 0.4, 0.1
    # wall thickens linearly with z; axial stretch 1 + c
    u = radial_field(m, lambda r, z: b * (r - TUBE_R_INNER) * z / TUBE_LENGTH,
                     uz=lambda z: c * z)
    z, h = thickness_vs_z(m, u)
    z_ref = np.unique(m.points[:, 2])
    assert np.allclose(z, (1 + c) * z_ref)
    assert np.allclose(h, (TUBE_R_OUTER - TUBE_R_INNER) * (1 + b * z_ref / TUBE_LENGTH))
    assert inner_radius_at_z0(m, u) == pytest.approx(TUBE_R_INNER)
    path = tmp_path / "thickness.csv"
    write_thickness_csv(path, z, h)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert open(path).readline().strip() == "z,thickness"
    assert np.array_equal(data[:, 0], z) and np.array_equal(data[:, 1], h)


def test_unwritable_paths_are_path_errors_and_leave_nothing(tmp_path):
    """issue 11: a missing folder, a folder in the way, a file as a parent: PathError naming
    the path and the reason; no temporary file is left."""
    from netdsl.errors import PathError
    from netdsl.output.writers import atomic_write_text, prepare_folder
    (tmp_path / "afile").write_text("keep")
    (tmp_path / "adir").mkdir()
    for target, reason in [(tmp_path / "missing" / "x.csv", "no such folder"),
                           (tmp_path / "adir", "is a folder"),
                           (tmp_path / "afile" / "x.csv", "its folder is a file")]:
        with pytest.raises(PathError, match=reason) as info:
            atomic_write_text(target, "text")
        assert str(target) in str(info.value)
    with pytest.raises(PathError, match="not a folder"):
        prepare_folder(tmp_path / "afile")
    with pytest.raises(PathError, match="cannot write into this folder"):
        prepare_folder(tmp_path / "afile" / "sub")
    assert (tmp_path / "afile").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"]


def test_the_api_run_is_the_readers_run(tmp_path, graft):
    import netdsl
    from netdsl.output import reader

    assert netdsl.Run is reader.Run and netdsl.read_run is reader.read_run
    nv = graft.num_vertices
    with TimeSeriesWriter(tmp_path, graft) as w:
        for t in (0.0, 0.5):
            w.write(t, {"theta": np.full(nv, 1.0 + t), "u": np.zeros((nv, 3))})
    (tmp_path / "summary.csv").write_text("t,theta_max\n0.0,1.0\n0.5,1.5\n")
    (tmp_path / "run.json").write_text('{"vertices": %d}' % nv)
    for run in (reader.read_run(tmp_path), reader.read_run(tmp_path / "fields.xdmf")):
        assert run.fields == ("theta", "u") and run.step_of(0.5) == 1
        assert np.array_equal(run.field("theta", time=0.5), np.full(nv, 1.5))
        assert run.field("u", step=0).shape == (nv, 3)
        assert run.summary["theta_max"].tolist() == [1.0, 1.5]
        assert run.report == {"vertices": nv}
        assert repr(run) == f"<netdsl.Run {str(run.path)!r}: {nv} vertices, 2 output times>"
    run.summary["theta_max"][:] = 0.0                       # a copy each time
    assert run.summary["theta_max"].tolist() == [1.0, 1.5]
    with pytest.raises(reader.RunFolderError, match=r"no output at t = 0.3 \(output times: 0, 0.5\)"):
        run.field("theta", time=0.3)
    with pytest.raises(NetdslError, match="time: expected a number, got 'x'"):
        run.step_of("x")
    with pytest.raises(reader.RunFolderError, match="step 2 out of range"):
        run.field("theta", step=2)
