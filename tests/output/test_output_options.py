"""[output] fields and compression: what fields.h5 holds and how, read back by h5py, meshio
and VTK's XDMF reader (ParaView's); the scene keys' checks."""

from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest

from netdsl import read_run, run_scene
from netdsl.cli import main
from netdsl.meshes import box_mesh, builtin_mesh
from netdsl.output.writers import CHUNK_BYTES, SeriesOptions, TimeSeriesWriter
from netdsl.scene.plan import make_plan
from netdsl.scene.schema import MODEL_FIELDS, SERIES_FIELDS, load_scene
from tests.scene.test_box_scenes import BOX
from tests.output.vtk_xdmf import read_xdmf

MODELS = Path(__file__).resolve().parents[2] / "models"


def fields_at(mesh, k):
    """Smooth vertex fields of output step k: u [nv,3], J [nv], sigma [nv,6], theta [nv]."""
    x = mesh.points
    voigt = np.column_stack([np.sin(x[:, 0] + c + k) for c in range(6)])
    return {"u": 0.1 * k * x, "J": 1.0 + k * x[:, 2], "sigma": voigt,
            "theta": 1.0 + 0.01 * k * x[:, 0] ** 2}


def full_tensor(voigt):
    xx, yy, zz, yz, xz, xy = voigt.T
    return np.stack([xx, xy, xz, xy, yy, yz, xz, yz, zz], axis=1)


def write_series(folder, mesh, options, steps=3):
    with TimeSeriesWriter(folder, mesh, options=options) as w:
        for k in range(steps):
            w.write(0.5 * k, fields_at(mesh, k))
    return folder / "fields.h5"


def test_gzip_subset_reads_back_in_h5py_meshio_and_vtk(tmp_path):

    mesh = builtin_mesh("graft", "coarse")
    h5 = write_series(tmp_path, mesh, SeriesOptions(("sigma", "J"), "gzip", 6))
    with h5py.File(h5, "r") as f:
        assert sorted(f) == ["mesh", "step_00000", "step_00001", "step_00002"]
        assert list(f["step_00002"]) == ["J", "sigma"]
        for d in (f["mesh/geometry"], f["mesh/topology"], f["step_00002/sigma"]):
            assert (d.compression, d.compression_opts, d.shuffle) == ("gzip", 6, True)
            assert d.chunks == d.shape             # small: one chunk each
        assert np.array_equal(f["step_00002/J"][()], fields_at(mesh, 2)["J"])
        assert np.array_equal(f["mesh/topology"][()], mesh.tets)

    with meshio.xdmf.TimeSeriesReader(tmp_path / "fields.xdmf") as r:
        points, _ = r.read_points_cells()
        t, data, _ = r.read_data(1)
    assert np.array_equal(points, mesh.points) and t == 0.5
    assert sorted(data) == ["J", "sigma"]
    assert np.array_equal(data["sigma"], full_tensor(fields_at(mesh, 1)["sigma"]))

    times, grid = read_xdmf(tmp_path / "fields.xdmf", 1.0)
    assert times == (0.0, 0.5, 1.0)
    assert (grid.GetNumberOfPoints(), grid.GetNumberOfCells()) == (mesh.num_vertices,
                                                                    mesh.num_tets)
    pd = grid.GetPointData()
    assert sorted(pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays())) == ["J", "sigma"]
    J = np.array([pd.GetArray("J").GetValue(i) for i in range(mesh.num_vertices)])
    assert np.array_equal(J, fields_at(mesh, 2)["J"])
    assert np.array_equal(pd.GetArray("sigma").GetTuple(3),
                          full_tensor(fields_at(mesh, 2)["sigma"])[3])


def test_datasets_are_cut_into_equal_chunks_of_at_most_chunk_bytes(tmp_path):
    mesh = box_mesh(30, 30, 30)                      # 29,791 vertices: sigma is 2.1 MB
    nv = mesh.num_vertices
    plain = write_series(tmp_path / "none", mesh, SeriesOptions(), steps=2)
    packed = write_series(tmp_path / "gzip", mesh, SeriesOptions(compression="gzip"), steps=2)
    with h5py.File(plain, "r") as f:
        sigma, J = f["step_00001/sigma"], f["step_00001/J"]
        assert (sigma.shape, sigma.chunks, sigma.compression) == ((nv, 9), (9931, 9), None)
        assert 2 * CHUNK_BYTES < sigma.nbytes <= 3 * CHUNK_BYTES    # 3 chunks: 3 x 9,931 rows
        assert J.chunks == (nv,)
        topology = f["mesh/topology"]                     # 162,000 tets: 5.2 MB in 5 chunks
        assert (topology.shape, topology.chunks) == ((162000, 4), (32400, 4))
        assert np.array_equal(sigma[()], full_tensor(fields_at(mesh, 1)["sigma"]))
    with h5py.File(packed, "r") as f:
        assert np.array_equal(f["step_00001/sigma"][()],
                              full_tensor(fields_at(mesh, 1)["sigma"]))
        assert f["step_00001/sigma"].compression_opts == 4
    assert packed.stat().st_size < 0.6 * plain.stat().st_size


def test_the_writer_refuses_lzf_and_a_field_it_is_not_given(tmp_path):
    mesh = builtin_mesh("graft", "coarse")
    with pytest.raises(ValueError, match="compression must be one of"):
        TimeSeriesWriter(tmp_path, mesh, options=SeriesOptions(compression="lzf"))
    with TimeSeriesWriter(tmp_path, mesh, options=SeriesOptions(("J", "Je"))) as w:
        with pytest.raises(ValueError, match=r"fields \['Je'\] are not among those given"):
            w.write(0.0, fields_at(mesh, 0))
        assert w.times == []


@pytest.mark.parametrize("scene, settings", [
    (MODELS / "graft_case1.toml", {"time.end": 0.1, "time.output_every": 0.1}),
    (MODELS / "aneurysm_case1.toml", {"time.end": 0.1, "time.output_every": 0.1}),
    ("box", {}),
], ids=["graft", "aneurysm-prescribed", "box-mechanics-alone"])
def test_the_names_a_scene_accepts_are_the_fields_a_run_writes(tmp_path, scene, settings):
    if scene == "box":
        scene = tmp_path / "box.toml"
        scene.write_text(BOX.format(extra=""))
    run_scene(scene, tmp_path / "out", resolution="coarse", settings=settings)
    with h5py.File(tmp_path / "out" / "fields.h5", "r") as f:
        written = set(f["step_00001"])
    loaded = load_scene(scene, {"mesh.resolution": '"coarse"'})
    species = set()
    if loaded.has_model:
        system = loaded.facts().system
        species = {x.name for x in (*system.states, *system.prescribed)}
    expected = set(SERIES_FIELDS) | (set(MODEL_FIELDS) | species if loaded.has_model else set())
    assert written == expected
    if scene.name == "aneurysm_case1.toml":
        assert "TGFb" in written                      # the prescribed species


def test_the_plan_carries_the_series_options():
    plan = make_plan(load_scene(MODELS / "graft_case1.toml", {
        "mesh.resolution": '"coarse"', "output.fields": '["theta", "C", "u"]',
        "output.compression": '"gzip"', "output.compression_level": "9"}))
    assert plan.series == SeriesOptions(("theta", "C", "u"), "gzip", 9)
    default = make_plan(load_scene(MODELS / "graft_case1.toml", {"mesh.resolution": '"coarse"'}))
    assert default.series == SeriesOptions(None, "none", 4)


@pytest.mark.parametrize("setting, message", [
    ('output.fields=["thetaa", "u"]', "[output.fields]: error: each name is a vertex field of "
     "the run: 'thetaa'; did you mean theta? (fields: u, J, Je, Jg, sigma, trsig, theta, "
     "k_theta, phi, A, B, C)"),
    ('output.fields=["C", "c"]', "'c'; did you mean C?"),
    ("output.fields=[]", "a list of one or more field names, each once (without the key every "
     "field is written), got []"),
    ('output.fields=["u", "u"]', "each once"),
    ("output.fields=[1]", "got [1]"),
    ('output.fields="u"', "[output.fields]: error: expected list, got str 'u'"),
    ('output.compression="lzf"', "[output.compression]: error: unknown value 'lzf' (one of "
     "none, gzip)"),
    ("output.compression_level=5", "[output.compression_level]: error: is the level of "
     "compression = \"gzip\" only: set output.compression too (--set "
     "output.compression=gzip), or drop --set output.compression_level"),
    ('output.compression="gzip" --set output.compression_level=0', "must be 1..9, got 0"),
    ('output.field=["u"]', "unknown key; did you mean output.fields?"),
])
def test_a_bad_output_key_is_one_line_and_exit_2(tmp_path, capsys, setting, message):
    sets = [part for s in setting.split(" --set ") for part in ("--set", s)]
    status = main(["simulate", str(MODELS / "graft_case1.toml"), "--resolution", "coarse",
                   "--out", str(tmp_path / "out"), *sets])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and message in err, err
    assert err.startswith(str(MODELS / "graft_case1.toml"))
    assert not (tmp_path / "out").exists()


def test_a_bad_field_of_a_scene_of_mechanics_alone_lists_its_fields(tmp_path, capsys):
    scene = tmp_path / "box.toml"
    scene.write_text(BOX.format(extra='[output]\nfields = ["u", "theta"]'))
    status = main(["simulate", str(scene), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2
    assert err == (f"{scene}: [output.fields]: error: each name is a vertex field of the run: "
                   "'theta' (fields: u, J, Je, Jg, sigma, trsig)\n")


def test_a_run_writes_the_chosen_fields_compressed_and_the_same_summary(tmp_path):
    base = ["simulate", str(MODELS / "graft_case1.toml"), "--resolution", "coarse",
            "--set", "time.end=1.0"]
    assert main([*base, "--out", str(tmp_path / "all")]) == 0
    assert main([*base, "--out", str(tmp_path / "some"), "--set", 'output.fields=["theta", "u"]',
                 "--set", 'output.compression="gzip"', "--set",
                 "output.compression_level=1"]) == 0
    some, every = read_run(tmp_path / "some"), read_run(tmp_path / "all")
    assert some.fields == ("u", "theta") and len(every.fields) == 12
    assert (some.field("theta", time=1.0) == every.field("theta", time=1.0)).all()
    assert (tmp_path / "some" / "summary.csv").read_text() == \
        (tmp_path / "all" / "summary.csv").read_text()
    with h5py.File(tmp_path / "some" / "fields.h5", "r") as f:
        assert (f["step_00002/u"].compression, f["step_00002/u"].compression_opts) == ("gzip", 1)
