"""netdsl compare: reading runs, P1 interpolation across meshes, statistics, exit status, errors."""

import argparse
import csv
from pathlib import Path

import numpy as np
import pytest

from netdsl.output.compare import (
    CompareError, P1Interpolator, common_times, compare_runs,
)
from netdsl.cli.compare import add_arguments, run as main
from netdsl.errors import NetdslError
from netdsl.output.reader import RunFolderError, read_run
from netdsl.meshes import TUBE_R_OUTER, graft_mesh, tube_mesh
from netdsl.output.writers import TimeSeriesWriter

SCENE = Path(__file__).resolve().parents[2] / "models" / "graft_case1.toml"
GRAD = np.array([1.0, -2.0, 3.0])


def linear(p):
    return 0.5 + p @ GRAD


def quadratic(p):
    return p[:, 0] ** 2 + 2.0 * p[:, 1] * p[:, 2] + p[:, 2] ** 2


def scene_fields(mesh, t, f=linear):
    """Fields shaped like a scene run's, all derived from f at the reference points."""
    p, nv = mesh.points, mesh.num_vertices
    v = f(p) * (1.0 + t)
    return {"u": np.column_stack([v, 2 * v, -v]), "J": 1 + 0.1 * v, "Je": np.ones(nv),
            "Jg": 1 + 0.1 * v, "sigma": np.zeros((nv, 6)), "trsig": -v, "theta": 1 + v,
            "k_theta": np.ones(nv), "phi": v, "A": v, "C": 2 * v}


def write_run(folder, mesh, times=(0.0, 1.0), fields=scene_fields):
    with TimeSeriesWriter(folder, mesh) as w:
        for t in times:
            w.write(t, fields(mesh, t))
    return folder


def run_main(*argv):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return main(parser.parse_args([str(a) for a in argv]))


@pytest.fixture(scope="module")
def coarse():
    return graft_mesh(2, 2, 5)


@pytest.fixture(scope="module")
def fine():
    return graft_mesh(5, 5, 8, bias="center")


def test_self_comparison_is_zero(tmp_path, coarse):
    a = read_run(write_run(tmp_path / "a", coarse))
    c = compare_runs(a, a, all_times=True)
    assert not c.interpolated
    assert [(r["t"], r["field"]) for r in c.rows] == [
        (t, n) for t in (0.0, 1.0) for n in ("u", "J", "trsig", "theta", "A", "C")]
    for r in c.rows:
        assert r["p5"] == r["p50"] == r["p95"] == r["max"] == 0.0
        assert r["range"] > 0 and r["p95_pct"] == 0.0


@pytest.mark.parametrize("swap", [False, True])
def test_linear_fields_interpolate_exactly(tmp_path, coarse, fine, swap):
    runs = [read_run(write_run(tmp_path / "coarse", coarse)),
            read_run(write_run(tmp_path / "fine", fine))]
    c = compare_runs(*(runs[::-1] if swap else runs))
    assert c.interpolated and c.fine.path.name == "fine" and c.outside_count == 0
    assert len(c.diffs["J"]) == fine.num_vertices
    assert {r["field"] for r in c.rows} == {"u", "J", "trsig", "theta", "A", "C"}
    for r in c.rows:
        assert r["t"] == 1.0 and r["max"] < 1e-12


def test_quadratic_converges_at_second_order():
    target = graft_mesh(13, 13, 27).points  # not nested in any source mesh
    errors = []
    for n in (2, 4, 8):
        src = graft_mesh(n, n, 2 * n)
        interp = P1Interpolator(src.points, src.tets, target)
        errors.append(np.abs(interp(quadratic(src.points)) - quadratic(target)).max())
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    assert np.all((orders > 1.8) & (orders < 2.2)), orders


def test_points_outside_a_curved_wall_take_the_nearest_tet():
    src, dst = tube_mesh(1, 5, 15), tube_mesh(2, 10, 16)
    interp = P1Interpolator(src.points, src.tets, dst.points)
    err = np.abs(interp(linear(src.points)) - linear(dst.points))
    out = interp.outside > 0
    r = np.hypot(dst.points[:, 0], dst.points[:, 1])
    assert out.any() and np.all(np.abs(r[out] - TUBE_R_OUTER) < 1e-12)  # only the outer wall
    sagitta = TUBE_R_OUTER * (1 - np.cos(np.pi / 20))  # chord depth of a 18-degree arc
    # distance to the clamped-barycentric point: at least the distance to the mesh, not far more
    assert sagitta / 2 < interp.outside.max() <= 2 * sagitta
    assert err[~out].max() < 1e-12
    assert np.all(err[out] <= np.linalg.norm(GRAD) * interp.outside[out] + 1e-12)
    assert np.allclose(interp.bary.sum(axis=1), 1.0) and np.all(interp.bary[out] >= 0)


def test_vector_field_interpolates_componentwise(coarse, fine):
    interp = P1Interpolator(coarse.points, coarse.tets, fine.points)
    assert np.allclose(interp(coarse.points * 2.0), fine.points * 2.0, atol=1e-12, rtol=0)


def test_statistics_match_numpy(tmp_path, coarse):
    rng = np.random.default_rng(1)
    nv = coarse.num_vertices
    noise = {n: rng.normal(size=nv) for n in ("J", "trsig", "theta", "A", "C")}
    du = rng.normal(size=(nv, 3))

    def perturbed(mesh, t):
        f = scene_fields(mesh, t)
        f.update({n: f[n] + noise[n] for n in noise}, u=f["u"] + du)
        return f

    a = write_run(tmp_path / "a", coarse, times=(1.0,))
    b = write_run(tmp_path / "b", coarse, times=(1.0,), fields=perturbed)
    out = tmp_path / "diff.csv"
    assert run_main(a, b, "--out", out) == 0
    rows = {r["field"]: r for r in csv.DictReader(out.read_text().splitlines())}
    ref = scene_fields(coarse, 1.0)
    expected = {n: (np.abs(noise[n]), ref[n]) for n in noise}
    expected["u"] = (np.linalg.norm(du, axis=1), np.linalg.norm(ref["u"], axis=1))
    assert set(rows) == set(expected)
    for name, (diff, field) in expected.items():
        r = {k: float(v) for k, v in rows[name].items() if k != "field"}
        p5, p50, p95 = np.percentile(diff, [5, 50, 95])
        span = field.max() - field.min()
        assert r["t"] == 1.0
        assert np.allclose([r["p5"], r["p50"], r["p95"], r["max"], r["range"]],
                           [p5, p50, p95, diff.max(), span], rtol=1e-14, atol=0)
        assert np.isclose(r["p95_pct"], 100 * p95 / span, rtol=1e-14)
        assert np.isclose(r["max_pct"], 100 * diff.max() / span, rtol=1e-14)


def test_common_times_and_time_selection(tmp_path, coarse):
    assert common_times([0.0, 0.5, 1.0], [0.0, 1.0 + 1e-12, 2.0]) == [(0.0, 0, 0), (1.0, 2, 1)]
    assert common_times([0.0, 0.5], [0.5 + 1e-8]) == []
    a = read_run(write_run(tmp_path / "a", coarse, times=(0.0, 0.5, 1.0, 1.5)))
    b = read_run(write_run(tmp_path / "b", coarse, times=(0.0, 1.0, 2.0)))
    assert {r["t"] for r in compare_runs(a, b).rows} == {1.0}
    assert {r["t"] for r in compare_runs(a, b, all_times=True).rows} == {0.0, 1.0}
    assert {r["t"] for r in compare_runs(a, b, time=0.0).rows} == {0.0}
    with pytest.raises(CompareError, match=r"--time 0.5: not an output time of both runs "
                                           r"\(common: 0, 1\)"):
        compare_runs(a, b, time=0.5)


def test_rtol_exit_status(tmp_path, coarse, capsys):
    def shifted(mesh, t):
        f = scene_fields(mesh, t)
        f["theta"] = f["theta"] + 0.01 * np.ptp(f["theta"])  # 1 % of the range everywhere
        return f

    a = write_run(tmp_path / "a", coarse)
    b = write_run(tmp_path / "b", coarse, fields=shifted)
    assert run_main(a, b, "--rtol", "0.02") == 0
    assert "all fields within --rtol 0.02" in capsys.readouterr().out
    assert run_main(a, b, "--rtol", "0.005", "--all-times") == 1
    out = capsys.readouterr().out
    fails = [line for line in out.splitlines() if line.startswith("FAIL")]
    assert len(fails) == 2 and all(line.startswith("FAIL theta at t = ") for line in fails)
    assert run_main(a, b) == 0  # no --rtol: report only
    with pytest.raises(CompareError, match="--rtol -1"):
        run_main(a, b, "--rtol", "-1")


def test_plot_and_table(tmp_path, coarse, fine, capsys):
    a = write_run(tmp_path / "a", coarse)
    b = write_run(tmp_path / "b", fine, fields=lambda m, t: scene_fields(m, t, quadratic))
    png = tmp_path / "h.png"
    assert run_main(a, b, "--plot", png) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert f"finer:   {b} ({fine.num_vertices} vertices" in out
    assert "interpolated (P1)" in out and "t = 1" in out
    assert all(f"\n{n} " in out for n in ("u", "J", "trsig", "theta", "A", "C"))


def test_errors(tmp_path, coarse):
    a = write_run(tmp_path / "a", coarse, times=(0.0, 1.0))
    with pytest.raises(RunFolderError, match="missing: no such run folder"):
        read_run(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunFolderError, match="empty: no fields.xdmf"):
        read_run(tmp_path / "empty")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "fields.xdmf").write_text("<Xdmf><Domain>")
    with pytest.raises(RunFolderError, match="not readable XDMF"):
        read_run(bad)
    broken = write_run(tmp_path / "broken", coarse)
    (broken / "fields.h5").write_bytes(b"not hdf5")
    with pytest.raises(RunFolderError, match="fields.h5: cannot read the mesh"):
        read_run(broken)
    later = write_run(tmp_path / "later", coarse, times=(2.0, 3.0))
    with pytest.raises(CompareError, match=r"have no common output time"):
        run_main(a, later)
    other = write_run(tmp_path / "other", coarse, fields=lambda m, t: {"B": np.zeros(m.num_vertices)})
    with pytest.raises(CompareError, match="have no common field at t = 1"):
        run_main(a, other)
    tube = write_run(tmp_path / "tube", tube_mesh(1, 5, 15))
    with pytest.raises(CompareError, match="do not mesh the same domain"):
        run_main(a, tube)
    assert issubclass(CompareError, NetdslError)


def test_end_to_end_coarse_graft_runs(tmp_path, capsys):
    from netdsl.cli import main as cli

    runs = []
    for res in ("coarse", "2"):
        runs.append(tmp_path / res)
        assert cli(["simulate", str(SCENE), "--resolution", res,
                    "--set", "time.end=1.0", "--out", str(runs[-1])]) == 0
    capsys.readouterr()
    out = tmp_path / "c.csv"
    assert run_main(*runs, "--out", out) == 0
    rows = {r["field"]: {k: float(v) for k, v in r.items() if k != "field"}
            for r in csv.DictReader(out.read_text().splitlines())}
    assert set(rows) >= {"u", "J", "trsig", "theta", "A", "B", "C"}
    for name, r in rows.items():
        assert r["t"] == 1.0 and 0 <= r["p5"] <= r["p50"] <= r["p95"] <= r["max"]
    for name in ("J", "theta", "A", "C"):  # smooth fields: coarse meshes agree to ~ 10 % of range
        assert rows[name]["range"] > 0 and rows[name]["p95_pct"] < 25, rows[name]


def test_a_uniform_field_is_measured_against_its_magnitude():
    from netdsl.output.compare import difference_stats

    uniform = np.full(50, 0.39) + 1e-17 * np.arange(50)    # ptp at round-off
    row = difference_stats(np.full(50, 3.3e-8), uniform)
    assert row["range"] == pytest.approx(0.39)
    assert row["p95_pct"] == pytest.approx(100 * 3.3e-8 / 0.39)
    row = difference_stats(np.full(50, 1e-3), np.linspace(0.0, 2.0, 50))
    assert row["range"] == 2.0 and row["max_pct"] == pytest.approx(0.05)
    assert np.isnan(difference_stats(np.zeros(3), np.zeros(3))["p95_pct"])
