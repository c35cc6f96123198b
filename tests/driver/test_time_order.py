"""time.scheme = "trbdf2": second order in time on a network with an exact solution (points),
the trapezoidal growth update, scenes (one-way and two-way) at fixed steps, and the error
controlled run (output times hit, counts in run.json). The paper's scheme stays the default."""

import csv
import json
import math
import os

import numpy as np
import pytest

from netdsl.api import load_model
from netdsl.chemistry.stepper import step_points
from netdsl.chemistry.trbdf2 import GAMMA, error_norm, trbdf2_points
from netdsl.cli import main
from netdsl.mechanics.growth import GrowthLaw

# A' = t - 2A (time input), B' = 2A - 50B (stiff), C' = C - C^2 (nonlinear)
NET = """
species A, B, C
param k = 2
param kb = 50
-> A @ t
A -> B @ k
B -> @ kb
C -> 2 C @ 1
2 C -> C @ 1
"""
C0 = np.array([1.0, 0.0, 0.1])


def exact(t):
    a = t / 2 - 0.25 + 1.25 * math.exp(-2 * t)
    cb = 1 / 2500 + 1 / 100 - 5 / 96
    b = t / 50 - 1 / 2500 - 1 / 100 + 5 / 96 * math.exp(-2 * t) + cb * math.exp(-50 * t)
    c = 1 / (1 + (1 / C0[2] - 1) * math.exp(-t))
    return np.array([a, b, c])


@pytest.fixture(scope="module")
def compiled():
    return load_model(NET).compile()


def fields(cs, t, n=1):
    f = np.zeros((n, cs.nf))
    f[:, list(cs.input_names).index("t")] = t
    return f


def integrate(cs, nsteps, scheme, t_end=1.0):
    h, c, t = t_end / nsteps, C0[None, :].copy(), 0.0
    for _ in range(nsteps):
        if scheme == "trbdf2":
            _, c, _ = trbdf2_points(cs, c, fields(cs, t), fields(cs, t + GAMMA * h),
                                    fields(cs, t + h), None, h)
        else:
            c = step_points(cs, c, fields(cs, t + h), None, h)
        t += h
    return c[0]


def test_the_network_solution_is_the_exact_one(compiled):
    from scipy.integrate import solve_ivp
    rhs = lambda t, y: [t - 2 * y[0], 2 * y[0] - 50 * y[1], y[2] - y[2] ** 2]  # noqa: E731
    ref = solve_ivp(rhs, (0, 1), C0, method="Radau", rtol=1e-12, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(ref, exact(1.0), rtol=1e-8)
    np.testing.assert_allclose(compiled.rates(C0[None], fields(compiled, 0.0))[0],
                               rhs(0.0, C0), rtol=1e-14)


def test_trbdf2_is_second_order_and_backward_euler_first(compiled):
    errors = {s: [np.abs(integrate(compiled, n, s) - exact(1.0)) for n in (10, 20, 40)]
              for s in ("trbdf2", "euler")}
    for k in range(3):
        e = [err[k] for err in errors["trbdf2"]]
        orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        assert orders.min() > 1.9, (k, orders)
        be = [err[k] for err in errors["euler"]]
        assert 0.8 < np.log2(be[1] / be[2]) < 1.2, k
        assert e[0] < 0.1 * be[0]                          # and far more accurate


def test_the_embedded_estimate_tracks_the_local_error(compiled):
    for h in (0.1, 0.05):
        t0 = 0.3
        c0 = exact(t0)[None, :]
        _, c1, est = trbdf2_points(compiled, c0, fields(compiled, t0),
                                   fields(compiled, t0 + GAMMA * h), fields(compiled, t0 + h),
                                   None, h)
        local = c1[0] - exact(t0 + h)
        big = np.abs(local) > 1e-10
        ratio = np.abs(est[0][big]) / np.abs(local[big])
        assert np.all((ratio > 0.2) & (ratio < 5)), ratio
    assert error_norm(est, c0, c1, 1e-3, 1e-6) == pytest.approx(
        np.max(np.abs(est) / (1e-6 + 1e-3 * np.maximum(np.abs(c0), np.abs(c1)))))


def test_trapezoidal_growth_update_is_second_order_in_the_change_of_c():
    law = GrowthLaw(species="C", gain=2.0, theta_a=-1.5, gamma=0.3)
    c = lambda t: 0.5 * (1 - np.cos(3 * t))  # noqa: E731

    def run(n, update):
        theta = np.ones(1)
        for i in range(n):
            dc = np.array([c((i + 1) / n) - c(i / n)])
            theta = law.advance(theta, dc, rule=update)
        return theta[0]

    ref = run(4096, "trapezoidal")
    e = [abs(run(n, "trapezoidal") - ref) for n in (10, 20, 40)]
    assert min(np.log2(e[0] / e[1]), np.log2(e[1] / e[2])) > 1.9
    e1 = [abs(run(n, "explicit") - ref) for n in (20, 40)]
    assert 0.8 < np.log2(e1[0] / e1[1]) < 1.2


def summary(folder):
    with open(folder / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def simulate(tmp_path, case, name, *settings):
    out = tmp_path / name
    assert main(["simulate", f"models/{case}.toml", "--resolution", "2", "--out", str(out),
                 *settings]) == 0
    return summary(out), json.loads((out / "run.json").read_text())


def final_fields(folder, names):
    import meshio
    with meshio.xdmf.TimeSeriesReader(str(folder / "fields.xdmf")) as reader:
        reader.read_points_cells()
        _, fields, _ = reader.read_data(reader.num_steps - 1)
    return {n: np.asarray(fields[n], float) for n in names}


@pytest.mark.parametrize("case,end,extra", [
    ("graft_case1", "2.0", ()), ("graft_case2", "1.0", ()),
    # A, B, C diffusing (Strang splitting; D·dt/h² up to ~0.3 on this mesh)
    ("graft_case1", "2.0", ("--set", "parameters.Dc=0.05"))])
def test_scene_is_second_order_in_time_one_way_and_two_way(tmp_path, case, end, extra):
    """Max-norm errors over the vertices of theta, C and J at the end against dt = 0.0125."""
    names = ("theta", "C", "A", "J")
    runs = {}
    for dt in ("0.2", "0.1", "0.05", "0.0125"):
        _, report = simulate(tmp_path, case, f"{case}_{dt}", "--set", f"time.end={end}",
                             "--set", f"time.dt={dt}", "--set", f"time.output_every={end}",
                             "--set", 'time.scheme="trbdf2"', "--set", "time.rtol=0", *extra)
        assert report["time_steps"]["scheme"] == "trbdf2"
        assert report["time_steps"]["rejected"] == 0
        runs[dt] = final_fields(tmp_path / f"{case}_{dt}", names)
    for name in names:
        e = [np.abs(runs[dt][name] - runs["0.0125"][name]).max()
             for dt in ("0.2", "0.1", "0.05")]
        orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        assert orders.min() > 1.8, (case, name, e)


def test_error_control_hits_the_output_times_and_reports_its_steps(tmp_path):
    ref, _ = simulate(tmp_path, "graft_case1", "ref", "--set", "time.end=2.0", "--set",
                      "time.dt=0.0125", "--set", "time.output_every=0.5", "--set",
                      'time.scheme="trbdf2"', "--set", "time.rtol=0")
    errors = {}
    for rtol in ("1e-3", "1e-4"):
        s, report = simulate(tmp_path, "graft_case1", rtol, "--set", "time.end=2.0",
                             "--set", "time.dt=0.5", "--set", "time.output_every=0.5",
                             "--set", 'time.scheme="trbdf2"', "--set", f"time.rtol={rtol}")
        np.testing.assert_array_equal(s["t"], [0.0, 0.5, 1.0, 1.5, 2.0])
        steps = report["time_steps"]
        assert steps["accepted"] >= 4 and steps["smallest_step"] <= 0.5
        errors[rtol] = (steps, max(np.max(np.abs(s[k] - ref[k]) / np.abs(ref[k]).max())
                                   for k in ("theta_max", "C_max", "J_max")))
    assert errors["1e-4"][0]["accepted"] > errors["1e-3"][0]["accepted"]
    assert errors["1e-3"][1] < 1e-2 and errors["1e-4"][1] < errors["1e-3"][1]


def test_error_control_ends_each_output_interval_without_a_sliver(tmp_path, monkeypatch):
    """Graft case 2, mesh level 2, rtol 1e-3: where the controller's step would end within
    two steps of an output time, the rest is taken in two even steps, so the step landing on
    an output time is never a sliver of the one before it (measured without the rule: ratios
    down to 0.069, 6 of 20 below 0.6, 81 steps; with it every ratio ≥ 1, 78 steps)."""
    from netdsl.chemistry import trbdf2
    steps = []
    accept = trbdf2.Controller.accept
    monkeypatch.setattr(trbdf2.Controller, "accept",
                        lambda self, h, err: steps.append(h) or accept(self, h, err))
    simulate(tmp_path, "graft_case2", "even", "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3")
    ends = np.cumsum(steps)
    landing = [i for i in range(1, len(steps))
               if abs(ends[i] / 0.5 - round(ends[i] / 0.5)) < 1e-9]
    assert len(landing) == 20
    assert min(steps[i] / steps[i - 1] for i in landing) >= 0.99


def test_a_repeated_two_way_step_is_kept_only_within_its_own_error_estimate(tmp_path,
                                                                           monkeypatch):
    """Graft case 4, mesh level 2, rtol 1e-3, the fast first year: a two-way step that is
    repeated with the solved stress keeps the repeat's solution, so the repeat's own error
    estimate must meet the tolerance. The first step's first trial sees a constant stress
    (no mechanics history yet) and passes; repeated with the stress rising over the step it
    estimates far more, and was kept all the same before (here 48; 155 on the reference
    mesh, where the first trial estimated 0.28)."""
    from netdsl.chemistry import trbdf2
    from netdsl.driver.trbdf2 import TrBdf2
    kept, last = [], [None]
    trial = TrBdf2.trial

    def recording_trial(self, t, h, end):
        out = trial(self, t, h, end)
        last[0] = out[2]
        return out
    accept = trbdf2.Controller.accept
    monkeypatch.setattr(TrBdf2, "trial", recording_trial)
    monkeypatch.setattr(trbdf2.Controller, "accept",
                        lambda self, h, err: kept.append(last[0]) or accept(self, h, err))
    _, report = simulate(tmp_path, "graft_case4", "kept", "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3",
                         "--set", "time.end=1.0")
    assert len(kept) == report["time_steps"]["accepted"] > 10
    assert max(kept) <= 1.0
    assert report["time_steps"]["smallest_step"] < 0.02


def test_a_failed_repeat_of_a_two_way_step_is_retried_smaller(tmp_path, monkeypatch):
    """With error control a repeat whose solve fails (here the first one, by a stand-in
    SolverError) rejects the step like a failed first trial, instead of ending the run."""
    from netdsl.driver.trbdf2 import TrBdf2
    from netdsl.errors import SolverError
    repeat, failed = TrBdf2.repeat, []

    def failing_once(self, *args):
        if not failed:
            failed.append(args[1])
            raise SolverError("stand-in failure")
        return repeat(self, *args)
    monkeypatch.setattr(TrBdf2, "repeat", failing_once)
    _, report = simulate(tmp_path, "graft_case4", "failed", "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3",
                         "--set", "time.end=0.5")
    assert failed and report["time_steps"]["rejected"] >= 1
    assert report["time_steps"]["smallest_step"] < failed[0]


def test_the_paper_scenes_say_euler_and_a_scene_without_a_scheme_gets_trbdf2(tmp_path):
    _, report = simulate(tmp_path, "graft_case1", "euler", "--set", "time.end=0.2", "--set",
                         "time.output_every=0.2")
    assert report["time_steps"] == {"scheme": "euler", "accepted": 4, "rejected": 0,
                                    "smallest_step": 0.05}
    # the same scene without its `scheme = "euler"` line: TR-BDF2 at the default rtol 1e-3, the
    # scene's dt (0.05) the first step and the output interval the largest
    text = open("models/graft_case1.toml", encoding="utf-8").read()
    lines = [ln for ln in text.splitlines() if not ln.startswith("scheme =")]
    assert len(lines) == len(text.splitlines()) - 1
    scene = tmp_path / "graft_case1.toml"
    scene.write_text("\n".join(lines).replace('model = "graft.net"', 'model = "'
                     + os.path.abspath("models/graft.net") + '"'), encoding="utf-8")
    out = tmp_path / "default"
    assert main(["simulate", str(scene), "--resolution", "2", "--out", str(out), "--set",
                 "time.end=2.0", "--set", "time.output_every=1.0"]) == 0
    steps = json.loads((out / "run.json").read_text())["time_steps"]
    assert steps["scheme"] == "trbdf2" and steps["rtol"] == 1e-3
    assert steps["smallest_step"] <= 0.05 + 1e-12 and steps["accepted"] < 40
    np.testing.assert_array_equal(summary(out)["t"], [0.0, 1.0, 2.0])
    # an error target on a scene that says euler is an error, not ignored
    assert main(["simulate", "models/graft_case1.toml", "--resolution", "2", "--out",
                 str(tmp_path / "bad"), "--set", "time.rtol=1e-3"]) == 2


@pytest.mark.slow
def test_error_control_with_diffusing_species_meets_its_tolerance(tmp_path):
    """Graft case 1 with A, B and C diffusing (Dc = 0.05 mm²/year, coarse): every summary column
    at time.rtol = 1e-3 and 1e-4 within 2e-3 and 3e-4 of 1e-6 (largest difference over times,
    relative to the column's largest value; measured 5.4e-4 and 1.0e-4). The Strang splitting's
    error is estimated by the swapped composition; with the chemistry's estimate alone 1e-3 gave
    4.8e-3 (A_min) in 69 steps."""
    runs = {}
    for rtol in ("1e-6", "1e-3", "1e-4"):
        out = tmp_path / rtol
        assert main(["simulate", "models/graft_case1.toml", "--resolution", "coarse", "--out",
                     str(out), "--set", "parameters.Dc=0.05", "--set", "time.scheme=trbdf2", "--set", f"time.rtol={rtol}"]) == 0
        runs[rtol] = summary(out)
    ref = runs["1e-6"]
    columns = [k for k in ref if k != "t" and np.abs(ref[k]).max() > 0]
    assert "A_min" in columns
    for rtol, bound in (("1e-3", 2e-3), ("1e-4", 3e-4)):
        worst = max(np.max(np.abs(runs[rtol][k] - ref[k])) / np.abs(ref[k]).max()
                    for k in columns)
        assert worst < bound, (rtol, worst)


def test_the_step_controller_continues_from_its_state():
    """`Controller.state()` → `restore` continues exactly: after a rejection the next accepted
    step does not grow, in the restored controller as in the original."""
    from netdsl.chemistry.trbdf2 import Controller

    ctl = Controller(h_max=1.0)
    ctl.first()
    ctl.accept(0.1, 0.5)
    ctl.reject(ctl.h, 8.0)
    copy = Controller(h_max=1.0)
    copy.restore(*ctl.state())
    assert copy.state() == ctl.state() and copy.state()[4] == 1.0
    for c in (ctl, copy):
        c.accept(c.h, 1e-6)
    # 0.1 grown by 0.9 / 0.5^(1/3), cut by 0.9 / 8^(1/3) = 0.45, then kept (not grown by 4)
    assert copy.h == ctl.h == pytest.approx(0.1 * 0.9 * 0.5 ** (-1 / 3) * 0.45, rel=1e-14)
    assert copy.report() == ctl.report()
