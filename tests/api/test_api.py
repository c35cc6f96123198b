"""The Python API (netdsl.api): real numbers, the same results as the CLI, clear errors."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import netdsl
from netdsl.cli.main import main as cli
from netdsl.errors import ModelError, NetdslError, NetSyntaxError, SceneError

MODELS = Path(__file__).resolve().parents[2] / "models"
ANEURYSM = MODELS / "aneurysm.net"
GRAFT1 = MODELS / "graft_case1.toml"


def read_csv(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module")
def aneurysm():
    return netdsl.load_model(ANEURYSM)


# ----- the package ----------------------------------------------------------------------------
def test_import_is_cheap_and_api_is_lazy():
    code = ("import sys, netdsl; heavy = [m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'sympy', 'numba', 'h5py', 'lark', 'scipy')]; print(heavy); "
            "assert not heavy, heavy; assert 'netdsl.api' not in sys.modules; "
            "print(netdsl.__version__)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    from netdsl import api
    assert netdsl.load_model is api.load_model and netdsl.Run is api.Run
    assert netdsl.NetdslError is NetdslError
    assert "run_scene" in dir(netdsl)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        netdsl.nope  # noqa: B018


# ----- models -----------------------------------------------------------------------------------
def test_model_properties(aneurysm):
    assert aneurysm.name == "aneurysm"
    assert aneurysm.species == ("MAPK", "Smad", "MMP", "TIMP")
    assert aneurysm.inputs == ("TGFb",)
    assert aneurysm.parameters == {"n_hill": 1.2, "ec50": 0.5, "k_hill": 1.0, "c_max": 0.5,
                                   "kd": 1.0, "Dm": 0.0, "a0": 1.0, "a_amp": 0.0, "s0": 0.2,
                                   "b": 0.05}
    assert set(aneurysm.derived_parameters) == {"s"}


def test_text_equals_file(aneurysm):
    text = netdsl.load_model(ANEURYSM.read_text(), name="copy")
    assert text.name == "copy" and text.species == aneurysm.species
    a = aneurysm.simulate(2, 0.5, inputs={"TGFb": 0.3})
    b = text.simulate(2, 0.5, inputs={"TGFb": 0.3})
    assert np.array_equal(a.c, b.c)


def test_compile_returns_kernels(aneurysm):
    compiled = aneurysm.compile(kd=2.0)
    assert compiled.state_names == aneurysm.species
    assert compiled.p_default[compiled.param_index("kd")] == 2.0
    # TGFb held as an input column: rates at c = 0 are the Hill production f(TGFb) = 1/2
    held = aneurysm.compile(fixed_inputs=["TGFb"])
    row = np.zeros((1, held.nf))
    row[0, held.input_index("TGFb")] = 0.5
    rates = held.rates(np.zeros((1, held.ns)), held.prescribe(row))[0]
    assert rates[held.state_names.index("MAPK")] == pytest.approx(0.5, rel=1e-12)


# ----- equilibrium: the analytic steady state of the aneurysm network ---------------------------
def hill(c, n=1.2, ec50=0.5):
    B = (ec50**n - 1) / (2 * ec50**n - 1)
    return B * c**n / ((B - 1) + c**n)


def test_equilibrium_is_the_analytic_steady_state(aneurysm):
    T = np.linspace(0, 1, 41)
    eq = aneurysm.equilibrium("TGFb", T)
    f1, f2 = hill(T), hill(hill(T))
    assert np.allclose(eq["MAPK"], f1, rtol=1e-9, atol=1e-12)
    assert np.allclose(eq["Smad"], f1, rtol=1e-9, atol=1e-12)
    assert np.allclose(eq["TIMP"], f2, rtol=1e-9, atol=1e-12)
    mmp = f2 * (1 - hill(f2))
    assert np.allclose(eq["MMP"], mmp, rtol=1e-9, atol=1e-12)
    assert eq["MMP"][20] == pytest.approx(0.25, rel=1e-10)             # TGFb = 0.5
    assert eq.stable.all() and (eq.max_real_eig < 0).all()
    # sensitivity (implicit function theorem) against the analytic derivative
    h = 1e-6
    T1 = T[1:-1]
    up, down = hill(hill(T1 + h)), hill(hill(T1 - h))
    dmmp = (up * (1 - hill(up)) - down * (1 - hill(down))) / (2 * h)
    assert np.allclose(eq.sensitivity_of("MMP")[1:-1], dmmp, rtol=1e-5, atol=1e-8)
    assert eq["TGFb"] is eq.values
    d = eq.as_dict()
    assert list(d) == ["TGFb", *aneurysm.species, *(f"d{s}/dTGFb" for s in aneurysm.species),
                       "stable"]


def test_equilibrium_peak(aneurysm):
    eq = aneurysm.equilibrium("TGFb", np.linspace(0, 1, 1001))
    k = int(np.argmax(eq["MMP"]))
    assert eq.values[k] == pytest.approx(0.487, abs=1e-9)
    assert eq["MMP"][k] == pytest.approx(0.2502, abs=5e-5)


def test_equilibrium_equals_cli_csv(aneurysm, tmp_path, capsys):
    out = tmp_path / "eq.csv"
    assert cli(["equilibrium", str(ANEURYSM), "--input", "TGFb=0:1:11", "--set", "kd=0.8",
                "--out", str(out)]) == 0
    ref = read_csv(out)
    got = aneurysm.equilibrium("TGFb", np.linspace(0, 1, 11), params={"kd": 0.8}).as_dict()
    assert list(got) == list(ref)
    for key in ref:
        assert np.array_equal(np.asarray(got[key], float), ref[key]), key


def test_equilibrium_along_parameters(aneurysm):
    # a plain parameter: c_max with TGFb prescribed at Z = 0 is TGFb itself
    eq = aneurysm.equilibrium("c_max", [0.25, 0.5], inputs={"Z": 0.0})
    assert np.allclose(eq["MAPK"], hill(np.array([0.25, 0.5])), rtol=1e-9)
    # a derived parameter (s multiplies TGFb) is swept as a number
    eq = aneurysm.equilibrium("s", [1.0], inputs={"Z": 0.0})
    assert eq["MMP"][0] == pytest.approx(0.25, rel=1e-10)


# ----- well-mixed ----------------------------------------------------------------------------------
def test_simulate_equals_cli_csv(aneurysm, tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert cli(["simulate", str(ANEURYSM), "--t-end", "5", "--dt", "0.5", "--set", "TGFb=0.4",
                "--set", "kd=0.8", "--out", str(out)]) == 0
    ref = read_csv(out)
    run = aneurysm.simulate(5, 0.5, inputs={"TGFb": 0.4}, params={"kd": 0.8})
    got = run.as_dict()
    assert list(got) == list(ref) == ["t", *aneurysm.species]
    for key in ref:           # the CSV holds 12 significant digits
        assert np.allclose(got[key], ref[key], rtol=1e-11, atol=1e-14), key
    assert run.t.shape == (11,) and run.c.shape == (11, 4)
    assert run["MMP"] is not None and run.final()["MMP"] == run["MMP"][-1]


def test_simulate_approaches_the_steady_state(aneurysm):
    run = aneurysm.simulate(40, 1.0, inputs={"TGFb": 0.5})
    assert run.final()["MAPK"] == pytest.approx(0.5, rel=1e-8)
    assert run.final()["MMP"] == pytest.approx(0.25, rel=1e-7)


def test_simulate_initial_values():
    model = netdsl.load_model("species A [init = 1]\nparam k = 2\nA -> @ k\n")
    run = model.simulate(1, 0.5)
    assert np.allclose(run["A"], np.exp(-2 * run.t), rtol=1e-6)
    run = model.simulate(1, 0.5, initial={"A": 3.0})
    assert run["A"][-1] == pytest.approx(3 * np.exp(-2), rel=1e-6)


# ----- errors --------------------------------------------------------------------------------------
def test_unknown_names_list_the_known_ones(aneurysm):
    with pytest.raises(ModelError, match="no parameter named 'kdd'") as err:
        aneurysm.simulate(1, 0.1, params={"kdd": 1})
    assert "c_max, kd, Dm" in str(err.value)
    with pytest.raises(ModelError, match="it is a parameter") as err:
        aneurysm.simulate(1, 0.1, inputs={"kd": 1})
    assert "TGFb, X, Y, Z" in str(err.value)
    with pytest.raises(ModelError, match="initial: no solved species named 'TGFb'"):
        aneurysm.simulate(1, 0.1, initial={"TGFb": 1})
    with pytest.raises(ModelError, match="'foo' is not an input or parameter") as err:
        aneurysm.equilibrium("foo", [1.0])
    assert "TGFb" in str(err.value) and "kd" in str(err.value)
    with pytest.raises(ModelError, match="no species named 'mmp'") as err:
        aneurysm.simulate(1, 0.5)["mmp"]
    assert "MAPK, Smad, MMP, TIMP" in str(err.value)


def test_bad_values(aneurysm, tmp_path):
    with pytest.raises(NetdslError, match="must be positive"):
        aneurysm.simulate(-1, 0.1)
    with pytest.raises(NetdslError, match="expected a number"):
        aneurysm.simulate(1, 0.1, params={"kd": "fast"})
    with pytest.raises(NetdslError, match="is swept"):
        aneurysm.equilibrium("TGFb", [0.5], inputs={"TGFb": 0.1})
    with pytest.raises(ModelError, match="no such model file") as err:
        netdsl.load_model(tmp_path / "missing.net")
    assert "missing.net" in str(err.value)
    with pytest.raises(NetSyntaxError) as err:
        netdsl.load_model("species A\nA -> @\n")
    assert err.value.line == 2
    with pytest.raises(NetdslError, match="expected a file path"):
        netdsl.load_model(42)


# ----- scenes and run folders ------------------------------------------------------------------------
SHORT = {"time.end": 0.5}


@pytest.fixture(scope="module")
def graft_runs(tmp_path_factory):
    """Graft case 1, coarse, to t = 0.5: once by the CLI and once by the API."""
    base = tmp_path_factory.mktemp("graft")
    assert cli(["simulate", str(GRAFT1), "--resolution", "coarse", "--set", "time.end=0.5",
                "--out", str(base / "cli")]) == 0
    run = netdsl.run_scene(GRAFT1, base / "api", resolution="coarse", settings=SHORT)
    return base, run


def test_scene_run_equals_cli(graft_runs):
    base, run = graft_runs
    ref = netdsl.read_run(base / "cli").summary
    assert list(run.summary) == list(ref)
    for key in ref:
        assert np.allclose(run.summary[key], ref[key], rtol=1e-9, atol=1e-12), key
    assert np.allclose(run.times, [0.0, 0.5])
    assert run.summary["theta_max"][-1] == pytest.approx(1.00833, abs=1e-5)


def test_run_folder_contents(graft_runs):
    base, run = graft_runs
    again = netdsl.read_run(base / "api")
    assert np.array_equal(again.points, run.points) and again.points.shape == (54, 3)
    assert run.tets.shape == (120, 4)
    assert {"u", "theta", "J", "A", "B", "C"} <= set(run.fields)
    theta = run.field("theta", time=0.5)
    assert theta.shape == (54,) and theta.max() == pytest.approx(run.summary["theta_max"][-1])
    assert np.array_equal(run.field("theta"), theta)
    assert np.array_equal(run.field("theta", step=0), np.ones(54))
    assert run.field("u").shape == (54, 3)
    report = run.report
    assert report["vertices"] == 54 and report["tets"] == 120
    assert report["coupling"] == "one-way" and report["newton_iterations"] > 0
    with pytest.raises(NetdslError, match="no output at t = 0.3 .*0, 0.5"):
        run.field("theta", time=0.3)
    with pytest.raises(NetdslError, match="no field named 'thet'.*theta"):
        run.field("thet")
    with pytest.raises(NetdslError, match="no such run folder"):
        netdsl.read_run(base / "nothing")


def test_load_scene_overrides():
    scene = netdsl.load_scene(GRAFT1, {"time.end": 2, "time.dt": 0.1}, resolution="coarse",
                              kdC=0.5, title="short")
    assert scene["time.end"] == 2 and scene["time.dt"] == 0.1
    assert scene["mesh.resolution"] == "coarse" and scene["title"] == "short"
    assert scene["parameters"]["kdC"] == 0.5
    assert scene.settings["mesh.resolution"] == '"coarse"'
    assert scene.data["time"]["end"] == 2
    assert "120 tets" in scene.describe()
    assert scene.model().species == ("A", "B", "C")
    with pytest.raises(SceneError, match=r"\[time.ed\]"):
        netdsl.load_scene(GRAFT1, {"time.ed": 1})
    with pytest.raises(SceneError, match="no such scene key"):
        scene["time.nope"]
    with pytest.raises(SceneError, match="cannot set a dict"):
        netdsl.load_scene(GRAFT1, {"time": {"end": 1}})


def test_load_scene_rejects_what_the_command_line_rejects(capsys):
    """load_scene(path, {"gain": 3}) fails as `--set gain=3` does, in load_scene."""
    with pytest.raises(SceneError) as info:
        netdsl.load_scene(GRAFT1, {"gain": 3})
    assert info.value.key == "parameters.gain" and "did you mean the scene key growth.gain" \
        in str(info.value)
    assert cli(["simulate", str(GRAFT1), "--set", "gain=3", "--out", "unused"]) == 2
    assert str(info.value) in capsys.readouterr().err
    for settings, key in [({"growth.gian": 3}, "growth.gian"), ({"time.scheme": "bogus"},
                                                                "time.scheme")]:
        with pytest.raises(SceneError) as info:
            netdsl.load_scene(GRAFT1, settings)
        assert info.value.key == key


def test_run_scene_from_scene_object(tmp_path):
    scene = netdsl.load_scene(GRAFT1, resolution="coarse")
    run = netdsl.run_scene(scene, tmp_path / "out", settings={"time.end": 0.1, "time.dt": 0.05,
                                                             "time.output_every": 0.1})
    assert np.allclose(run.times, [0.0, 0.1])
    assert run.summary["theta_max"][-1] > 1.0
