"""`netdsl sensitivity`: SALib wiring (Ishigami), the vectorized network evaluation against
the plain equilibrium and well-mixed paths, Hill defaults and rule options as parameters
(also those named in models/aneurysm.net), the aneurysm's MMP* with only TGFb varied, network
chunks and scene samples on the Dask executor, bad input."""

import csv
import time
from pathlib import Path

import numpy as np
import pytest

from netdsl import sensitivity as sa
from netdsl.chemistry.equilibrium import sweep as eq_sweep
from netdsl.chemistry.wellmixed import simulate_well_mixed
from netdsl.cli.main import main
from netdsl.codegen import compile_system
from netdsl.errors import NetdslError
from netdsl.executor import Executor
from netdsl.formats import load_model

ROOT = Path(__file__).resolve().parents[2]
ANEURYSM = str(ROOT / "models" / "aneurysm.net")

HILL_NET = """
defaults n = n_hill, EC50 = ec50, kH = kH_all
param n_hill = 1.2
param ec50 = 0.5
param kH_all = 1
param wM = 1
param kd = 1
species TGFb [prescribed = 0.5]
species MAPK, Smad, MMP, TIMP
TGFb => MAPK
TGFb => Smad
MAPK & !TIMP => MMP [w = wM]
Smad => TIMP [EC50 = 0.45]
MAPK -> @ kd
Smad -> @ kd
MMP -> @ kd
TIMP -> @ kd
"""


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def ishigami(X, a=7.0, b=0.1):
    return np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])


def test_sobol_indices_of_the_ishigami_function_match_the_analytic_values():
    names, bounds = ["x1", "x2", "x3"], [(-np.pi, np.pi)] * 3
    a = sa.analyse(names, bounds, ishigami, "sobol", 1024)
    assert a.X.shape == (1024 * 8, 3)
    exact_s1, exact_st = [0.3139, 0.4424, 0.0], [0.5576, 0.4424, 0.2437]
    si = a.indices
    for j in range(3):
        assert abs(si["S1"][j] - exact_s1[j]) <= si["S1_conf"][j], (j, si["S1"][j])
        assert abs(si["ST"][j] - exact_st[j]) <= si["ST_conf"][j], (j, si["ST"][j])
    # the interaction x1-x3 is the one second-order effect (V13/V = 0.2437)
    assert abs(si["S2"][0, 2] - 0.2437) <= si["S2_conf"][0, 2]
    # Morris and FAST through the same path rank x2, x1 above x3 (mu*) and give S1 near
    m = sa.analyse(names, bounds, ishigami, "morris", 64)
    assert m.X.shape == (64 * 4, 3) and m.indices["mu_star"][2] < m.indices["mu_star"][1]
    f = sa.analyse(names, bounds, ishigami, "fast", 1024)
    assert np.allclose(f.indices["S1"], exact_s1, atol=0.05)


def test_aneurysm_mmp_at_equilibrium_with_only_tgfb_varied_has_s1_one(tmp_path):
    out = tmp_path / "sa"
    assert main(["sensitivity", ANEURYSM, "--observe", "MMP", "--at-equilibrium",
                 "--vary", "TGFb=0.3:0.7", "--samples", "256", "--out", str(out), "--plot"]) == 0
    rows = _csv(out / "indices.csv")
    assert list(rows[0]) == ["parameter", "low", "high", "nominal", "S1", "S1_conf", "ST",
                             "ST_conf", "local_dY_du", "local_range_effect"]
    (row,) = rows
    assert row["parameter"] == "TGFb" and float(row["nominal"]) == 0.5
    assert float(row["S1"]) == pytest.approx(1.0, abs=max(0.02, float(row["S1_conf"])))
    assert float(row["ST"]) == pytest.approx(1.0, abs=0.02)
    # the local IFT sensitivity at TGFb = 0.5 is the one `netdsl equilibrium` reports
    network = load_model(ANEURYSM)
    system = network.to_ode_system().with_fixed_inputs(["TGFb"])
    ref = eq_sweep(compile_system(system), "TGFb", [0.5], system.input_row({}), None)
    dmmp = ref.sensitivity[0, ref.state_names.index("MMP")]
    assert float(row["local_dY_du"]) == pytest.approx(dmmp, rel=1e-8)
    samples = _csv(out / "samples.csv")
    assert len(samples) == 256 * 3 and list(samples[0]) == ["TGFb", "MMP"]
    png = (out / "indices.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_hill_defaults_and_rule_options_are_variable_and_match_plain_runs(tmp_path):
    net = tmp_path / "hill.net"
    net.write_text(HILL_NET)
    vary = {"n_hill": (1.1, 1.4), "ec50": (0.4, 0.52), "wM": (0.5, 1.0), "kd": (0.5, 2.0)}
    model = sa.NetworkModel(str(net), "MMP", vary, at_equilibrium=True)
    assert model.compiled.param_names == ("kH_all",)   # the varied ones are input columns
    X = np.array([[1.15, 0.45, 0.7, 0.8], [1.35, 0.51, 0.9, 1.7], [1.2, 0.5, 1.0, 1.0]])
    Y = model(X)
    network = load_model(str(net))
    system = network.to_ode_system()            # plain kernels, the parameters in p
    compiled = compile_system(system)

    def params(x):
        p = np.array(system.param_values)
        for name, v in zip(vary, x):
            p[compiled.param_index(name)] = v
        return p

    for x, y in zip(X, Y):
        ref = eq_sweep(compiled, "kd", [x[3]], system.input_row({}), params(x))
        assert y == pytest.approx(ref.column("MMP")[0], rel=1e-10, abs=1e-13)
    # local IFT sensitivities at the nominal point = equilibrium sweeps along each parameter
    local = model.local()
    for j, name in enumerate(vary):
        ref = eq_sweep(compiled, name, [model.nominal[j]], system.input_row({}), None)
        assert local[j] == pytest.approx(ref.sensitivity[0, 2], rel=1e-7, abs=1e-12), name
    # an EC50 range that makes a Hill term invalid somewhere in the box is refused up front
    with pytest.raises(NetdslError, match="Hill term .* is invalid at"):
        sa.NetworkModel(str(net), "MMP", {"n_hill": (1.0, 1.4), "ec50": (0.4, 0.55)},
                        at_equilibrium=True)
    # --t-end: each sample is the well-mixed run with those parameters
    model = sa.NetworkModel(str(net), "MMP", vary, t_end=1.5)
    Y = model(X[:2])
    for x, y in zip(X[:2], Y):
        _, c = simulate_well_mixed(compiled, np.array(system.initial), system.input_row({}),
                                   params(x), 1.5, 1.5, rtol=1e-8, atol=1e-11)
        assert y == pytest.approx(c[-1, 2], rel=1e-6)


def test_which_hill_parameters_control_mmp_cli_morris_and_fast(tmp_path):
    net = tmp_path / "hill.net"
    net.write_text(HILL_NET)
    for method, cols in (("morris", ["mu_star", "mu_star_conf", "sigma", "mu"]),
                         ("fast", ["S1", "S1_conf", "ST", "ST_conf"])):
        out = tmp_path / method
        assert main(["sensitivity", str(net), "--observe", "MMP", "--at-equilibrium",
                     "--vary", "n_hill=1.1:1.4", "--vary", "ec50=0.4:0.52",
                     "--vary", "wM=0.5:1", "--method", method, "--samples", "128",
                     "--out", str(out)]) == 0
        rows = _csv(out / "indices.csv")
        assert [r["parameter"] for r in rows] == ["n_hill", "ec50", "wM"]
        assert list(rows[0])[4:8] == cols
        assert not (out / "second_order.csv").exists()


def test_which_hill_parameters_control_mmp_at_tgfb_half_in_the_aneurysm_model(tmp_path):
    """models/aneurysm.net names its Hill defaults (n_hill, ec50, k_hill): the issue's question."""
    out = tmp_path / "hill"
    vary = ["n_hill=1.1:1.4", "ec50=0.4:0.53", "k_hill=0.5:2", "kd=0.5:2"]
    assert main(["sensitivity", ANEURYSM, "--observe", "MMP", "--at-equilibrium",
                 "--input", "TGFb=0.5", *sum((["--vary", v] for v in vary), []),
                 "--samples", "256", "--out", str(out)]) == 0
    rows = {r["parameter"]: r for r in _csv(out / "indices.csv")}
    assert list(rows) == ["n_hill", "ec50", "k_hill", "kd"]
    # TGFb sits at EC50, where f = 1/2 for every n: n does not matter there, locally or globally
    assert float(rows["n_hill"]["ST"]) < 0.01
    assert abs(float(rows["n_hill"]["local_dY_du"])) < 1e-12
    # the production and decay rates control MMP*, EC50 less
    for name in ("k_hill", "kd"):
        assert float(rows[name]["ST"]) > 0.5
    assert 0.02 < float(rows["ec50"]["ST"]) < 0.5
    # each sample is the plain steady state of the model with those parameters set
    model = sa.NetworkModel(ANEURYSM, "MMP", {"n_hill": (1.1, 1.4), "ec50": (0.4, 0.53)},
                            at_equilibrium=True, settings={"TGFb": "0.5"})
    X = np.array([[1.2, 0.5], [1.35, 0.42], [1.15, 0.52]])
    Y = model(X)
    assert Y[0] == pytest.approx(0.25, rel=1e-12)       # docs/theory.md §10.3
    network = load_model(ANEURYSM)
    for x, y in zip(X, Y):
        system = network.to_ode_system({"n_hill": x[0], "ec50": x[1]}).with_fixed_inputs(
            ["TGFb"])
        ref = eq_sweep(compile_system(system), "TGFb", [0.5], system.input_row({}), None)
        assert y == pytest.approx(ref.column("MMP")[0], rel=1e-10, abs=1e-13)


@pytest.fixture(scope="module")
def executor():
    with Executor(workers=2, quiet=True) as ex:
        yield ex


def test_network_chunks_on_two_dask_workers_equal_the_in_process_path(executor, monkeypatch):
    vary = {"kd": (0.5, 2.0), "c_max": (0.3, 0.7), "n_hill": (1.1, 1.4), "ec50": (0.4, 0.52)}
    X = sa.sample(list(vary), list(vary.values()), "sobol", 32)         # 320 samples
    whole = sa.NetworkModel(ANEURYSM, "MMP", vary, at_equilibrium=True, chunk=len(X))(X)
    in_process = sa.NetworkModel(ANEURYSM, "MMP", vary, at_equilibrium=True, chunk=50)
    on_dask = sa.NetworkModel(ANEURYSM, "MMP", vary, at_equilibrium=True, chunk=50,
                              executor=executor, log=None)
    # a point's steady state does not depend on the other points of its batch
    assert np.array_equal(in_process(X), whole)
    assert np.array_equal(on_dask(X), whole)           # 7 tasks on 2 workers
    # time courses too
    tc = dict(t_end=2.0, chunk=16)
    assert np.array_equal(sa.NetworkModel(ANEURYSM, "MMP", vary, **tc)(X[:40]),
                          sa.NetworkModel(ANEURYSM, "MMP", vary, executor=executor, **tc)(
                              X[:40]))
    # without an executor, a slow first chunk sends the rest to a local cluster
    started = []

    class Local:
        def __init__(self, **kwargs):
            started.append(kwargs)

        def __enter__(self):
            return executor

        def __exit__(self, *exc):
            pass

    monkeypatch.setattr("netdsl.executor.Executor", Local)
    monkeypatch.setattr("netdsl.executor.default_workers", lambda: 2)
    monkeypatch.setattr(sa, "DASK_AFTER_S", 0.0)
    assert np.array_equal(sa.NetworkModel(ANEURYSM, "MMP", vary, at_equilibrium=True,
                                          chunk=50, log=None)(X), whole)
    assert len(started) == 1


def test_a_scene_column_at_a_time_with_each_sample_a_dask_task(executor, tmp_path):
    settings = {"mesh.resolution": '"coarse"', "time.end": "0.4", "time.output_every": "0.2"}
    analysis, rows = sa.run_sensitivity(
        str(ROOT / "models" / "graft_case1.toml"), "theta_max@0.4", {"kdC": (0.2, 0.4)},
        tmp_path / "sa", method="morris", samples=2, settings=settings, executor=executor)
    assert analysis.X.shape == (4, 1) and np.all(analysis.Y > 1.0)
    # a smaller decay of C gives more growth
    order = np.argsort(analysis.X[:, 0])
    assert analysis.Y[order[0]] >= analysis.Y[order[-1]]
    assert rows[0][0] == "kdC" and rows[0][4] > 0          # mu_star
    assert len(_csv(tmp_path / "sa" / "samples.csv")) == 4

    class NoRuns:
        def run(self, fn, tasks):
            raise AssertionError("checked before any run")

    for observe, message in (("theta_max@0.3", "not an output time"),
                             ("theta_max@5", "outside the run"), ("nope@0.4", "no column")):
        with pytest.raises(NetdslError, match=message):
            sa.run_sensitivity(str(ROOT / "models" / "graft_case1.toml"), observe,
                               {"kdC": (0.2, 0.4)}, tmp_path / "sb", method="morris",
                               samples=2, settings=settings, executor=NoRuns())


@pytest.mark.parametrize("args, message", [
    (["--vary", "nonsense=0:1"], "not a parameter or input"),
    (["--vary", "kd=1:1"], "empty range"),
    (["--vary", "kd=2:1"], "empty range"),
    (["--vary", "kd=1"], "expected NAME=LOW:HIGH"),
    (["--vary", "kd=0.5:2", "--observe", "Nope"], "no solved species"),
    ([], "nothing to vary"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, message):
    start = time.perf_counter()
    observe = [] if "--observe" in args else ["--observe", "MMP"]
    assert main(["sensitivity", ANEURYSM, *observe, "--at-equilibrium", *args,
                 "--out", str(tmp_path / "x")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert time.perf_counter() - start < 10
    assert not (tmp_path / "x").exists()


def test_a_network_on_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    start = time.perf_counter()
    assert main(["sensitivity", ANEURYSM, "--observe", "MMP", "--at-equilibrium",
                 "--vary", "kd=0.5:2", "--samples", "8", "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "2", "--out", str(tmp_path / "x")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "no Dask scheduler answered" in lines[0], lines
    assert time.perf_counter() - start < 10
    assert not (tmp_path / "x").exists()


def test_bad_scene_input_and_unreachable_scheduler(tmp_path, capsys):
    scene = str(ROOT / "models" / "aneurysm_case1.toml")
    for args, message in ((["--vary", "nonsense=0:1"], "not a scene key nor a parameter"),
                          (["--vary", "Dm=0:1e-3", "--scheduler", "tcp://127.0.0.1:9",
                            "--scheduler-timeout", "2"], "no Dask scheduler answered")):
        start = time.perf_counter()
        assert main(["sensitivity", scene, "--observe", "theta_max@8", *args, "--samples", "2",
                     "--method", "morris", "--out", str(tmp_path / "x")]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], lines
        assert time.perf_counter() - start < 10
