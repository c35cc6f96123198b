"""Scenes end to end on coarse meshes: outputs, the growth relation, effects switched off."""

import csv

import meshio
import numpy as np

from netdsl.cli import main
from netdsl.scene.plan import make_plan
from netdsl.scene.schema import load_scene


def summary(folder):
    with open(folder / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_graft_case1_coarse_follows_theta_equals_one_plus_c(tmp_path):
    out = tmp_path / "g1"
    assert main(["simulate", "models/graft_case1.toml", "--resolution", "coarse", "--out",
                 str(out), "--set", "time.end=2.0", "--set", "time.output_every=0.5"]) == 0
    s = summary(out)
    assert np.allclose(s["t"], [0, 0.5, 1, 1.5, 2])
    # k(theta) is within 0.2% of 1 here, so theta ~ 1 + C at every vertex (docs/theory.md §3.4)
    with meshio.xdmf.TimeSeriesReader(str(out / "fields.xdmf")) as reader:
        reader.read_points_cells()
        for k in range(reader.num_steps):
            t, data, _ = reader.read_data(k)
            assert np.allclose(data["theta"], 1 + data["C"], rtol=0, atol=2e-3 * data["C"].max()
                               + 1e-12)
    assert np.all(np.diff(s["theta_max"]) > 0) and np.all(np.diff(s["volume"]) > 0)
    assert s["J_max"][-1] > 1.1 and abs(s["trsig_max"][0]) < 1e-12


def test_a_scene_without_growth_builds_no_mechanics(tmp_path):
    scene = tmp_path / "chem.toml"
    scene.write_text(f'model = "{(__import__("pathlib").Path("models/graft.net")).resolve()}"\n'
                     '[mesh]\nbuiltin = "graft"\nresolution = "coarse"\n'
                     '[time]\nend = 1.0\ndt = 0.1\n[parameters]\nDc = 1e-3\n')
    plan = make_plan(load_scene(scene))
    assert plan.mechanics is None and plan.coupling == "none"
    assert "mechanics: off" in plan.describe()
    assert main(["simulate", str(scene), "--out", str(tmp_path / "o")]) == 0
    s = summary(tmp_path / "o")
    assert s["J_max"][-1] == 1.0 and s["C_max"][-1] > 0


def thickness(folder):
    data = np.loadtxt(folder / "thickness_vs_z.csv", delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1]


def test_aneurysm_case1_coarse_forms_at_z0(tmp_path):
    out = tmp_path / "a1"
    assert main(["simulate", "models/aneurysm_case1.toml", "--resolution", "coarse",
                 "--out", str(out), "--set", "time.output_every=2.0", "--plot"]) == 0
    s = summary(out)
    # theta ~ 1 + 6.5 MMP with MMP* = 0.25 at Z = 0: J reaches ~2.5-3 by year 8
    assert 2.4 < s["J_max"][-1] < 3.0 and 2.4 < s["theta_max"][-1] < 2.7
    assert s["volume"][-1] > 1.6 * s["volume"][0]
    assert s["inner_radius_z0"][-1] > 1.3 * 0.5
    z, h = thickness(out)
    assert h[0] > 0.99 * h.max() and h[0] > 1.4 * h[-1]   # plateau: TGFb is flat near Z = 0
    assert (out / "thickness_vs_z.png").exists()


def test_aneurysm_case3_coarse_has_two_maxima_off_center(tmp_path):
    out = tmp_path / "a3"
    assert main(["simulate", "models/aneurysm_case3.toml", "--resolution", "coarse",
                 "--out", str(out), "--set", "time.output_every=4.0"]) == 0
    z, h = thickness(out)
    peak = z[np.argmax(h)]
    # TGFb = exp(-|Z|^3/3) = 0.5 at |Z| = (3 ln 2)^(1/3) = 1.277 (deformed Z a little larger)
    assert 1.0 < peak < 1.6 and h[np.argmax(h)] > h[0] * 1.05


def test_aneurysm_with_fast_diffusion_thickens_uniformly(tmp_path):
    out = tmp_path / "aD"
    assert main(["simulate", "models/aneurysm_case1.toml", "--resolution", "coarse",
                 "--out", str(out), "--set", "time.output_every=4.0", "--set", "Dm=10.0"]) == 0
    z, h = thickness(out)
    # MMP's reach sqrt(D / kd) = 3.2 mm spans the 3 mm tube: the whole wall thickens about
    # evenly (with D = 0 the wall thickens 1.6x at Z = 0 and not at all at Z = 3)
    assert h.min() > 0.15 * 1.1 and h.max() / h.min() < 1.15


def test_the_mechanics_record_interpolates_through_its_last_states():
    """Fields m(t) = t² recorded at t = 0, 1, 2, 3 (three kept): at t = 4 the quadratic
    through the last three gives 16, the line through the last two 2·9 − 4 = 14; a repeat's
    end values replace nothing and count as the last point."""
    from netdsl.driver.record import MechanicsRecord, lagrange
    from netdsl.driver.state import StepState

    record = MechanicsRecord(drive=0)
    state = StepState.initial([0.0], 2)
    for t in (0.0, 1.0, 2.0, 3.0):
        state.mech_fields = {"J": np.full(2, t * t), "tr_sigma": np.full(2, -t)}
        state.c = np.full((2, 1), t)
        record.add(t, state)
    assert [t for t, _ in record.history] == [1.0, 2.0, 3.0]
    record.order = 3
    np.testing.assert_allclose(record.at(4.0, None, None)["J"], 16.0, rtol=1e-14)
    np.testing.assert_allclose(record.at(4.0, None, None)["drive"], 4.0, rtol=1e-14)
    record.order = 2
    np.testing.assert_allclose(record.at(4.0, None, None)["J"], 14.0, rtol=1e-14)
    end = (4.0, {"J": np.full(2, 20.0), "tr_sigma": np.zeros(2), "drive": np.zeros(2)})
    np.testing.assert_allclose(record.at(3.5, end, None)["J"], 14.5, rtol=1e-14)
    record.choose_order(4.0, lambda predicted: abs(predicted["J"][0] - 16.0))
    assert record.order == 3
    assert lagrange([(1.0, {"J": 1.0}), (1.0, {"J": 2.0})], 5.0) == {"J": 2.0}
