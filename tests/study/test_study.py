"""Convergence studies: order and Richardson arithmetic on synthetic data, analysis of a
synthetic grid, and one tiny real study (graft, levels 1-2, dt 0.2/0.1, 0.4 year)."""

import argparse
import csv
import math

import numpy as np
import pytest

from netdsl import study
from netdsl.cli import study as study_cli
from netdsl.errors import NetdslError
from netdsl.meshes import builtin_mesh


def test_observed_orders_recover_the_exponent():
    h = np.array([0.4, 0.25, 0.1, 0.06])
    assert np.allclose(study.observed_orders(h, 3.0 * h**2), 2.0)
    assert np.allclose(study.observed_orders(h, 0.5 * h**1.5), 1.5)
    p = study.observed_orders([0.2, 0.1, 0.05], [1e-2, 1e-3, 0.0])   # last is the reference
    assert p[0] == pytest.approx(math.log2(10)) and math.isnan(p[1])


@pytest.mark.parametrize("h", [[0.4, 0.2, 0.1], [0.5, 0.31, 0.17]])
@pytest.mark.parametrize("p", [1.0, 2.0, 2.7])
def test_richardson_recovers_limit_and_order(h, p):
    h = np.array(h)
    q = 2.0 + 0.5 * h**p
    limit, order = study.richardson(h, q)
    assert limit == pytest.approx(2.0, abs=1e-10) and order == pytest.approx(p, rel=1e-8)
    # only the three finest runs count
    limit, order = study.richardson(np.r_[0.9, h], np.r_[77.0, q])
    assert limit == pytest.approx(2.0, abs=1e-10)


def test_richardson_refuses_non_monotone_data():
    assert all(math.isnan(x) for x in study.richardson([0.4, 0.2, 0.1], [1.0, 1.2, 1.1]))
    assert study.richardson([0.4, 0.2, 0.1], [1.0, 1.5, 1.5])[0] == 1.5


def _row(level, dt, q, bias="none", order=2):
    mesh = builtin_mesh("graft", level)
    return {"name": f"L{level}-{bias}-P{order}-dt{dt:g}", "level": level, "bias": bias,
            "order": order, "dt": dt,
            "backend": "skfem", "group": (bias, "skfem"), "status": "ok",
            "tets": mesh.num_tets, "h_mm": (mesh.volume() / mesh.num_tets) ** (1 / 3),
            "qoi": {"J_max": q}}


def test_analyse_synthetic_grid_errors_axes_orders():
    # q(h, dt) = 1 + 0.3 h^2 + 0.8 dt: exact orders 2 in h (against the finest) are biased by
    # the reference's own error, so test the arithmetic against a hand computation instead
    levels, dts = (1, 2, 3, 4), (0.2, 0.1, 0.05)
    rows = []
    for k in levels:
        for dt in dts:
            r = _row(k, dt, 0.0)
            r["qoi"]["J_max"] = 1 + 0.3 * r["h_mm"] ** 2 + 0.8 * dt
            rows.append(r)
    s = study.analyse(rows)
    ref = next(r for r in rows if r["level"] == 4 and r["dt"] == 0.05)
    assert all(r["reference"] == ref["name"] for r in rows) and ref["err_J_max"] == 0
    assert ref["axis"] == "mesh+time"
    mesh_axis = [r for r in rows if r["axis"] == "mesh"]
    time_axis = [r for r in rows if r["axis"] == "time"]
    assert [r["level"] for r in mesh_axis] == [1, 2, 3] and [r["dt"] for r in time_axis] == \
        [0.2, 0.1]
    r1, r2 = mesh_axis[0], mesh_axis[1]
    expected = math.log(r1["err_J_max"] / r2["err_J_max"]) / math.log(r1["h_mm"] / r2["h_mm"])
    assert r2["order_mesh_J_max"] == pytest.approx(expected)
    # time errors are exactly 0.8 (dt - 0.05): order between 0.2 and 0.1 is log(3)/log(2)
    t = {r["dt"]: r for r in time_axis}
    assert t[0.1]["order_time_J_max"] == pytest.approx(math.log(3) / math.log(2))
    # Richardson along time recovers the dt -> 0 limit at the finest mesh exactly (linear in dt)
    rich = {x["axis"]: x for x in s.richardson}
    assert rich["time"]["limit"] == pytest.approx(1 + 0.3 * ref["h_mm"] ** 2, rel=1e-10)
    assert rich["time"]["order"] == pytest.approx(1.0, rel=1e-8)
    assert rich["mesh"]["order"] == pytest.approx(2.0, rel=1e-6)
    # combined error: relative to the largest |q| of the group
    scale = max(r["qoi"]["J_max"] for r in rows)
    assert rows[0]["error"] == pytest.approx(rows[0]["err_J_max"] / scale)


def test_analyse_p1_axis_is_measured_against_the_finest_p2_run():
    rows = [_row(k, 0.1, 1 + 0.5 * k ** -2.0 + (0.2 * k ** -1.0 if o == 1 else 0.0), order=o)
            for o in (1, 2) for k in (1, 2, 3)]
    s = study.analyse(rows)
    ref = rows[-1]
    assert ref["order"] == 2 and ref["level"] == 3
    assert all(r["reference"] == ref["name"] for r in rows)
    p1 = [r for r in rows if r["order"] == 1]
    assert [r["axis"] for r in p1] == ["mesh_p1"] * 3
    assert p1[-1]["err_J_max"] == pytest.approx(0.2 / 3)          # P1 on the finest mesh
    assert "order_mesh_p1_J_max" in p1[1] and "order_mesh_p1_J_max" in study.csv_columns(s)
    assert study.axis_names(s) == ["mesh", "mesh_p1", "time"]


def test_analyse_failed_reference_gives_no_errors():
    rows = [_row(1, 0.1, 1.2), _row(2, 0.1, 1.1)]
    rows[1]["status"] = "failed: mechanics did not converge"
    study.analyse(rows)
    assert math.isnan(rows[0]["err_J_max"]) and rows[0]["reference"] == ""


def test_parse_levels_and_lists():
    assert study.parse_levels("1..6") == [1, 2, 3, 4, 5, 6]
    assert study.parse_levels("5,1,3") == [1, 3, 5]
    for bad in ("0..3", "a..b", "7"):
        with pytest.raises(NetdslError):
            study.parse_levels(bad)
    assert study.parse_list("0.2, 0.1", float) == [0.2, 0.1]
    with pytest.raises(NetdslError, match="--time-steps"):
        study.parse_list("0.2,x", float, "--time-steps")


def test_probe_points_are_mesh_vertices_on_every_level():
    for kind, (_, x) in study.PROBES.items():
        for level in range(1, 7):
            points = builtin_mesh(kind, level, bias="center").points
            assert np.allclose(points[study.probe_vertex(points, x)], x, atol=1e-12)


@pytest.mark.slow
def test_tiny_graft_study_writes_csv_markdown_and_plot(tmp_path):
    parser = argparse.ArgumentParser()
    study_cli.add_arguments(parser)
    out = tmp_path / "study"
    sys_args = ["models/graft_case1.toml", "--mesh-levels", "1..2", "--time-steps", "0.2,0.1",
                "--order", "1,2", "--workers", "2", "--out", str(out), "--plot",
                "--set", "time.end=0.4", "--set", "time.output_every=0.4"]
    args = parser.parse_args(sys_args)
    assert study_cli.run(args) == 0
    with open(out / "study.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["name"] for r in rows] == [f"L{k}-scene-P{o}-dt{dt}-skfem" for o in (1, 2)
                                         for k in (1, 2) for dt in ("0.2", "0.1")]
    qois = ["J@top_centre", "trsig@top_centre", "C@top_centre", *study.GLOBAL_QOIS]
    for column in study.COST_COLUMNS + qois + [f"err_{q}" for q in qois]:
        assert column in rows[0], column
    for r in rows:
        assert r["status"] == "ok" and r["reference"] == "L2-scene-P2-dt0.1-skfem"
        for column in ["vertices", "tets", "dofs", "h_mm", "run_s", "peak_mb",
                       "newton_iterations", "error", *qois, *(f"err_{q}" for q in qois)]:
            assert math.isfinite(float(r[column])), column
        assert float(r["peak_mb"]) > 50 and r["failure"] == ""
    assert [int(r["tets"]) for r in rows] == [120, 120, 324, 324] * 2
    assert int(rows[0]["dofs"]) == 3 * 54 and int(rows[4]["dofs"]) == 3 * (54 + 221)
    assert [r["axis"] for r in rows[:4]] == ["", "mesh_p1", "", "mesh_p1"]   # 221 edges
    assert float(rows[-1]["error"]) == 0 and float(rows[0]["error"]) > 0
    assert float(rows[0]["J@top_centre"]) > 1.0          # the graft grows at its top centre
    text = (out / "study.md").read_text()
    assert "| L1-scene-P1-dt0.2-skfem |" in text and "Richardson" in text
    png = (out / "error_vs_time.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    for r in rows:
        assert (out / r["name"] / "summary.csv").exists()
    # --reuse: the same study again runs nothing and writes the same table
    stamps = {r["name"]: (out / r["name"] / "fields.h5").stat().st_mtime_ns for r in rows}
    before = (out / "study.csv").read_text()
    assert study_cli.run(parser.parse_args([*sys_args, "--reuse"])) == 0
    assert {n: (out / n / "fields.h5").stat().st_mtime_ns for n in stamps} == stamps
    assert (out / "study.csv").read_text() == before
    # neither --reuse nor --overwrite: refused before any work, nothing touched
    with pytest.raises(NetdslError, match="refusing to replace.*earlier study"):
        study_cli.run(parser.parse_args(sys_args))
    assert {n: (out / n / "fields.h5").stat().st_mtime_ns for n in stamps} == stamps
    # the variant's record: the schema sweeps write too
    from netdsl.output.variants import read_variant
    record, result = read_variant(out / rows[0]["name"])
    assert set(record) == {"settings", "scene_sha256", "model_sha256"}
    assert record["settings"]["mesh.resolution"] == "1" and result["status"] == "ok"
    assert {"error", "wall_s", "cpu_s", "peak_mb", "run_s", "newton_iterations", "qoi",
            "warmup_s", "vertices", "tets", "dofs", "h_mm"} <= set(result)
    assert result["wall_s"] > result["run_s"] > 0
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]   # no partial left


def test_a_saved_result_is_reused_only_with_the_same_record(tmp_path):
    from netdsl.output import variants

    record = variants.variant_record({"time.dt": "0.1"}, "models/graft_case1.toml",
                                     "models/graft.net")
    assert len(record["scene_sha256"]) == len(record["model_sha256"]) == 64
    result = {"status": "ok", "error": "", "run_s": 1.5, "qoi": {"J_max": 1.2}}
    variants.write_variant(tmp_path, record, result)
    assert variants.saved_result(tmp_path, record) is None         # no summary.csv: not a run
    (tmp_path / "summary.csv").write_text("t,J_max\n0,1.2\n")
    assert variants.saved_result(tmp_path, record) == result
    assert variants.read_variant(tmp_path) == (record, result)
    other = {**record, "settings": {"time.dt": "0.05"}}
    assert variants.saved_result(tmp_path, other) is None
    variants.write_variant(tmp_path, record, {"status": "failed", "error": "diverged"})
    assert variants.saved_result(tmp_path, record) is None
    assert (tmp_path / variants.FAILED_FILE).read_text() == "diverged\n"
    variants.write_variant(tmp_path, record, result)                 # ok again: FAILED goes
    assert not (tmp_path / variants.FAILED_FILE).exists()
    (tmp_path / variants.RESULT_FILE).write_text("{not json")
    assert variants.saved_result(tmp_path, record) is None
    assert variants.read_variant(tmp_path) is None
    assert sorted(f.name for f in tmp_path.iterdir()) == ["summary.csv", variants.RESULT_FILE]
