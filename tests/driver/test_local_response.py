"""Two-way TR-BDF2: the stage's mechanical inputs respond to the local driving species
(`OdeSystem.with_local_response`, docs/theory.md §8.6), and with error control the coupling's
own error is estimated and corrected."""

import csv
import json

import numpy as np
import pytest

from netdsl.api import load_model
from netdsl.cli import main
from netdsl.codegen import compile_system
from netdsl.driver.coupling import Coupling
from netdsl.driver.trbdf2 import TrBdf2

from tests.codegen.test_kernels import check_all_derivatives
from tests.driver.test_stability import FEEDBACK_NET, FEEDBACK_SCENE

# tr_sigma enters directly (A) and through a prescribed species (S, as TGFb in the aneurysm)
NET = """
species S [prescribed = 1 + 2*tr_sigma + J]
species A, C
param k = 3
-> A @ k*exp(-tr_sigma)
S => C
A -> C @ 1
C -> @ 2
"""


@pytest.fixture(scope="module")
def systems():
    base = load_model(NET).network.to_ode_system()
    return base, base.with_local_response("C", ("tr_sigma", "J"))


def test_the_response_columns_come_last_and_zero_slopes_give_the_same_rates(systems):
    base, local = systems
    names = [s.name for s in local.inputs]
    assert names[:len(base.inputs)] == [s.name for s in base.inputs]
    assert names[len(base.inputs):] == ["tr_sigma'", "J'", "C'"]
    cb, cl = compile_system(base), compile_system(local)
    rng = np.random.default_rng(0)
    c = rng.uniform(0.1, 2.0, (5, cb.ns))
    f = cb.prescribe(rng.uniform(-0.2, 0.5, (5, cb.nf)), None)
    extra = np.column_stack([np.zeros((5, 2)), rng.uniform(0, 1, 5)])
    np.testing.assert_allclose(cl.rates(c, np.column_stack([f, extra]), None),
                               cb.rates(c, f, None), rtol=1e-14)


def test_the_rates_see_the_response_and_every_derivative_is_the_finite_difference(systems):
    base, local = systems
    cb, cl = compile_system(base), compile_system(local)
    names = list(cl.input_names)
    c = np.array([0.7, 1.3])               # A, C
    f = np.zeros(cl.nf)
    f[names.index("tr_sigma")], f[names.index("J")] = 0.2, 1.1
    f[names.index("tr_sigma'")], f[names.index("J'")], f[names.index("C'")] = -0.8, 0.3, 1.0
    p = np.asarray(local.param_values, float)
    # m -> m + m'(C - C'): the base rates at tr_sigma = 0.2 - 0.8*0.3, J = 1.1 + 0.3*0.3, with
    # the prescribed S evaluated there
    g = np.zeros(cb.nf)
    base_names = list(cb.input_names)
    g[base_names.index("tr_sigma")], g[base_names.index("J")] = 0.2 - 0.8 * 0.3, 1.1 + 0.09
    g = cb.prescribe(g[None], p)
    np.testing.assert_allclose(cl.rates(c[None], f[None], p), cb.rates(c[None], g, p),
                               rtol=1e-13)
    check_all_derivatives(cl, c, f, p)


def _summary(folder):
    with open(folder / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _feedback(tmp_path, name, *settings):
    (tmp_path / "feedback.net").write_text(FEEDBACK_NET)
    scene = tmp_path / "feedback.toml"
    scene.write_text(FEEDBACK_SCENE)
    out = tmp_path / name
    args = ["simulate", str(scene), "--resolution", "coarse", "--out", str(out)]
    for s in settings:
        args += ["--set", s]
    assert main(args) == 0
    return _summary(out)["C_max"]


@pytest.mark.slow
def test_the_local_response_settles_where_extrapolated_inputs_saw(tmp_path, monkeypatch):
    """The feedback scene of tests/driver/test_stability.py (compression shuts off production) with
    TR-BDF2 at fixed steps of 0.5 year: both overshoot in the first step (no history yet); then
    the extrapolated stress saws about the steady state and does not settle, while the local
    response decays to the fixed point of the fully coupled (Aitken) scheme."""
    coupled = _feedback(tmp_path, "aitken", "coupling.iterations=30")[-1]
    local = _feedback(tmp_path, "local", 'time.scheme="trbdf2"', "time.rtol=0")
    assert local[-1] == pytest.approx(coupled, rel=2e-3)
    assert np.all(np.diff(local[1:]) < 0)                     # monotone decay after step 1
    slopes = Coupling.slopes
    monkeypatch.setattr(Coupling, "slopes",
                        lambda self: {m: 0 * v for m, v in slopes(self).items()})
    explicit = _feedback(tmp_path, "explicit", 'time.scheme="trbdf2"', "time.rtol=0")
    d = np.diff(explicit[6:])
    assert np.all(d[1:] * d[:-1] < 0)                         # sawtooth from t = 3 year
    assert abs(explicit[-1] - coupled) > 0.3 * coupled


@pytest.mark.parametrize("case", ["graft_case4", "graft_case2"])
def test_error_control_of_a_two_way_case_meets_its_tolerance(tmp_path, case):
    """Coarse mesh, every summary column at time.rtol = 1e-3 and 1e-4 against 1e-6 (largest
    difference over times, relative to the column's largest value): within 2e-3 and 3e-4
    (rtol is a per-step target; measured 5.3e-4, 2.5e-4 for graft case 4 and 8.5e-4, 2.4e-4
    for graft case 2). Graft case 4 has the stress switch on the growth species C (without the
    coupling's estimate 1e-3 gave 7.7e-3 in C_max); in graft case 2 the stress acts on A,
    which is not the growth species (with the coupling's estimate on C alone 1e-3 gave 3.7e-3
    in A_min and 1e-4 1.4e-3)."""
    runs = {}
    for rtol in ("1e-6", "1e-3", "1e-4"):
        out = tmp_path / rtol
        assert main(["simulate", f"models/{case}.toml", "--resolution", "coarse", "--out",
                     str(out), "--set", "time.scheme=trbdf2", "--set", f"time.rtol={rtol}"]) == 0
        runs[rtol] = (_summary(out), json.loads((out / "run.json").read_text()))
    ref = runs["1e-6"][0]
    columns = [k for k in ref if k != "t" and np.abs(ref[k]).max() > 0]
    assert {"A_min", "B_max", "C_mean", "theta_max", "J_max", "trsig_max"} <= set(columns)
    for rtol, bound in (("1e-3", 2e-3), ("1e-4", 3e-4)):
        s = runs[rtol][0]
        worst = max(np.max(np.abs(s[k] - ref[k])) / np.abs(ref[k]).max() for k in columns)
        assert worst < bound, (rtol, worst)
    assert runs["1e-3"][1]["time_steps"]["accepted"] < runs["1e-4"][1]["time_steps"]["accepted"]


def test_a_two_way_step_whose_coupling_error_stays_above_tolerance_is_rejected(tmp_path,
                                                                               monkeypatch):
    """Graft case 4, coarse, rtol 1e-3: the repeats do not bring every step's coupling
    estimate below 1 (they diverge near the switch); such a step is retried smaller, so every
    accepted step's error is within the tolerance (before: 8 of 122 steps accepted above 1,
    up to 4.4)."""
    from netdsl.chemistry import trbdf2

    errors = []
    accept = trbdf2.Controller.accept
    monkeypatch.setattr(trbdf2.Controller, "accept",
                        lambda self, h, err: (errors.append(err), accept(self, h, err))[1])
    out = tmp_path / "run"
    assert main(["simulate", "models/graft_case4.toml", "--resolution", "coarse", "--out",
                 str(out), "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3"]) == 0
    steps = json.loads((out / "run.json").read_text())["time_steps"]
    assert len(errors) == steps["accepted"] and max(errors) <= 1.0


def test_accelerated_repeats_converge_where_plain_ones_stall(tmp_path, monkeypatch):
    """Graft case 4, coarse, rtol 1e-3: a plain repeat (the solved fields as the new end
    values) multiplies the coupling's estimate by about the loop's gain over the step, an
    Anderson repeat (the second on) solves the loop's dominant part, and a first repeat
    relaxed by the gain the last twice-repeated step measured does most of that already.
    Measured median factors of the first two repeats in steps of 0.1 year or more (the
    loop's gain grows with the step; the small steps of the first year hardly need it):
    plain 0.68 and 0.73; Anderson from the second 2.2 and 0.084; relaxed first, then
    Anderson 0.23 and 0.058. Accepted steps 127, 71 and 79 (Newton iterations of the last
    two 187 and 211: on this mesh the relaxation breaks even over first steps 0.05, 0.025
    and 0.02 year, 187 / 204 / 210 iterations without it and 211 / 208 / 207 with it; on the
    reference mesh 325 / 312 without, 310 / 279 with it, first steps 0.05 and 0.02). This
    case's steps follow its coupling errors chaotically: after another network's TR-BDF2 ran
    in the same process, the run differed from the first step size's 10th digit on and took
    76 steps instead of 79, the relaxed factors 0.21 and 0.15; hence the margins."""
    from netdsl.driver import acceleration

    def run(name):
        estimates, last = [], {}            # last: the repeat count and h of the last trial
        error, trial = Coupling.error, TrBdf2.trial

        def logged(self, predicted=None):
            value = error(self, predicted)
            if predicted is None:
                estimates.append((last["count"], value, last["h"]))
            return value

        def counted(self, t, h, end):
            last["count"] = 0 if end is None else last["count"] + 1
            last["h"] = h
            return trial(self, t, h, end)

        with monkeypatch.context() as m:
            m.setattr(Coupling, "error", logged)
            m.setattr(TrBdf2, "trial", counted)
            if name == "plain":
                m.setattr(acceleration.Anderson, "next", lambda self, x, g, w: g.copy())
            if name != "relaxed":
                m.setattr(Coupling, "first_relaxation", lambda self, h: 1.0)
            out = tmp_path / name
            assert main(["simulate", "models/graft_case4.toml", "--resolution", "coarse",
                         "--out", str(out), "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3"]) == 0
        steps = json.loads((out / "run.json").read_text())["time_steps"]["accepted"]
        passes = {}
        for k, value, h in estimates:
            if k == 0:
                passes = {}
                chains.setdefault(name, []).append(passes)
                late.setdefault(name, []).append(h >= 0.1)
            passes[k] = value
        return steps

    chains, late = {}, {}
    plain, accelerated, relaxed = run("plain"), run("anderson"), run("relaxed")
    ratio = lambda name, k: np.median([p[k] / p[k - 1] for p, big in  # noqa: E731
                                       zip(chains[name], late[name]) if k in p and big])
    assert ratio("plain", 1) > 0.4 and ratio("plain", 2) > 0.4
    assert ratio("anderson", 1) > 0.4 and ratio("anderson", 2) < 0.2
    assert ratio("relaxed", 1) < 0.3 and ratio("relaxed", 2) < 0.2
    assert max(relaxed, accelerated) < 0.8 * plain
