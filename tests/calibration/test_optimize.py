"""netdsl.calibration.optimize.fit on a least-squares objective whose optimum, Fisher
information and intervals are known in closed form: y(t) = X(t) theta with normal noise
sigma, theta the linear values of x on their scales (LinearObjective, also used by the API
and CLI tests)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.stats import chi2, norm

from netdsl.calibration.objective import Estimated, Objective
from netdsl.calibration.optimize import fit
from netdsl.calibration.scales import linear_derivative, to_linear
from netdsl.errors import NetdslError
from netdsl.executor import Executor

Z95 = norm.ppf(0.975)


class LinearObjective(Objective):
    """f(x) = sum ½ ln(2π σ²) + ½ ((X θ - m) / σ)², θ = to_linear(x, scales).

    times [k], design X [k, n], measurements m [k]; ``pids``: a folder where each evaluation
    touches a file named by its process id; ``fail_above``: +inf where x[0] is above it;
    ``raise_above``: an exception there; ``die_above``: the process exits there;
    ``with_fisher``: whether ``fisher`` answers.
    Only the optimiser's evaluations (value_and_gradient) touch ``pids``."""

    def __init__(self, times, design, measured, sigma, estimated_args, *, pids=None,
                 fail_above=None, raise_above=None, die_above=None, with_fisher=True):
        self.args = (times, design, measured, sigma, estimated_args)
        self.options = {"pids": pids, "fail_above": fail_above, "raise_above": raise_above,
                        "die_above": die_above, "with_fisher": with_fisher}
        self.t, self.X, self.m = (np.asarray(a, float) for a in (times, design, measured))
        self.sigma = float(sigma)
        names, scales, lower, upper, nominal = estimated_args
        self.estimated = Estimated(tuple(names), tuple(scales), np.asarray(lower, float),
                                   np.asarray(upper, float), np.asarray(nominal, float))

    def _residual(self, x):
        theta = to_linear(x, self.estimated.scales)
        return (self.X @ theta - self.m) / self.sigma

    def value_and_gradient(self, x):
        x = np.asarray(x, float)
        if self.options.get("die_above") is not None and x[0] > self.options["die_above"]:
            os._exit(1)                                 # the worker process dies
        if self.options["pids"] is not None:
            (Path(self.options["pids"]) / str(os.getpid())).touch()
        if self.options["raise_above"] is not None and x[0] > self.options["raise_above"]:
            raise ValueError(f"x[0] = {x[0]:.3g} is out of the model's range")
        if self.options["fail_above"] is not None and x[0] > self.options["fail_above"]:
            return np.inf, np.full(len(x), np.nan)
        r = self._residual(x)
        f = 0.5 * len(r) * np.log(2 * np.pi * self.sigma ** 2) + 0.5 * r @ r
        g = (self.X.T @ r / self.sigma) * linear_derivative(x, self.estimated.scales)
        return float(f), g

    def fisher(self, x):
        if not self.options["with_fisher"]:
            return None
        d = linear_derivative(x, self.estimated.scales)
        return (self.X * d).T @ (self.X * d) / self.sigma ** 2

    def llh_chi2(self, x):
        r = self._residual(x)
        nllh = 0.5 * len(r) * np.log(2 * np.pi * self.sigma ** 2) + 0.5 * r @ r
        return -float(nllh), float(r @ r)

    def simulation_table(self, x):
        import pandas as pd

        theta = to_linear(x, self.estimated.scales)
        return pd.DataFrame({"observableId": "y", "simulationConditionId": "c0",
                             "time": self.t, "measurement": self.m,
                             "simulation": self.X @ theta})

    def __reduce__(self):
        return _rebuild, (self.args, self.options)


def _rebuild(args, options):
    return LinearObjective(*args, **options)


def straight_line(scales=("lin", "lin"), bounds=((-10, 10), (-10, 10)), nominal=(0.5, 0.5),
                  seed=1, sigma=0.1, **options) -> LinearObjective:
    """y = a + b t at 11 times in [0, 1], a = 1, b = 2, noise sigma (seeded)."""
    t = np.linspace(0.0, 1.0, 11)
    design = np.column_stack([np.ones_like(t), t])
    rng = np.random.default_rng(seed)
    measured = design @ np.array([1.0, 2.0]) + sigma * rng.standard_normal(len(t))
    lower, upper = zip(*bounds)
    return LinearObjective(t, design, measured, sigma,
                           (("a", "b"), scales, lower, upper, nominal), **options)


def analytic(objective: LinearObjective):
    """(theta*, covariance [n, n]) of the linear least-squares problem (linear values)."""
    X, m, s = objective.X, objective.m, objective.sigma
    cov = np.linalg.inv(X.T @ X) * s ** 2
    return cov @ X.T @ m / s ** 2, cov


class InsideObjective(LinearObjective):
    """The same, as an objective that runs in parallel itself (its starts run here)."""

    parallel_inside = True

    def __reduce__(self):
        raise AssertionError("an objective with parallel_inside is never sent to a worker")


@pytest.fixture(scope="module")
def executor():
    with Executor(workers=2, quiet=True) as ex:
        yield ex


def wald(objective, theta, cov, i):
    """The analytic Wald interval of parameter i on the linear scale (through its scale)."""
    scale = objective.estimated.scales[i]
    if scale == "lin":
        half = Z95 * np.sqrt(cov[i, i])
        return theta[i] - half, theta[i] + half
    # on log10: sd(x) = sd(theta) / (theta ln 10); the interval mapped back by 10**
    half = Z95 * np.sqrt(cov[i, i]) / (theta[i] * np.log(10.0))
    return theta[i] * 10.0 ** -half, theta[i] * 10.0 ** half


# ----------------------------------------------------------------------------- optimum, intervals

def test_fides_finds_the_least_squares_optimum_and_its_wald_intervals(executor):
    objective = straight_line()
    theta, cov = analytic(objective)
    fitted = fit(objective, starts=4, executor=executor, progress=False)
    np.testing.assert_allclose(fitted.x, theta, rtol=1e-7)
    np.testing.assert_allclose(fitted.linear, theta, rtol=1e-7)
    r = (objective.X @ theta - objective.m) / objective.sigma
    assert fitted.chi2 == pytest.approx(r @ r, rel=1e-9)
    assert fitted.llh == pytest.approx(-fitted.fval, rel=1e-12)
    assert fitted.fval == pytest.approx(
        0.5 * 11 * np.log(2 * np.pi * 0.01) + 0.5 * r @ r, rel=1e-10)
    assert fitted.interval_method == "fisher" and fitted.confidence == 0.95
    for i, name in enumerate(("a", "b")):
        np.testing.assert_allclose(fitted.intervals[name], wald(objective, theta, cov, i),
                                   rtol=1e-9)
    assert len(fitted.fvals) == 4 and np.all(np.diff(fitted.fvals) >= 0)
    assert [s["ok"] for s in fitted.starts] == [True] * 4
    assert fitted.fevals == sum(s["evaluations"] for s in fitted.starts) > 4


def test_lbfgsb_on_a_log10_scale_without_fisher_uses_the_gradients_hessian(executor):
    objective = straight_line(scales=("lin", "log10"), bounds=((-10, 10), (-2, 2)),
                              nominal=(0.5, 0.0), with_fisher=False)
    theta, cov = analytic(objective)
    fitted = fit(objective, starts=3, optimizer="lbfgsb", executor=executor, progress=False)
    np.testing.assert_allclose(fitted.linear, theta, rtol=1e-5)
    assert fitted.x[1] == pytest.approx(np.log10(theta[1]), rel=1e-5)
    assert fitted.optimizer == "lbfgsb"
    for i, name in enumerate(("a", "b")):
        np.testing.assert_allclose(fitted.intervals[name], wald(objective, theta, cov, i),
                                   rtol=1e-4)


def test_profile_intervals_match_the_chi2_interval_of_the_quadratic_likelihood(executor):
    """For a linear model the profile log-likelihood is exactly quadratic: its 95 % interval
    is theta ± sqrt(chi2_1(0.95) cov_ii)."""
    objective = straight_line()
    theta, cov = analytic(objective)
    fitted = fit(objective, starts=2, profile=True, executor=executor, progress=False)
    assert fitted.interval_method == "profile"
    for i, name in enumerate(("a", "b")):
        half = np.sqrt(chi2.ppf(0.95, 1) * cov[i, i])
        low, high = fitted.intervals[name]
        assert low == pytest.approx(theta[i] - half, abs=0.01 * half)
        assert high == pytest.approx(theta[i] + half, abs=0.01 * half)
        xs, ratios = fitted.profiles[name]
        assert ratios.max() == pytest.approx(1.0) and ratios.min() < np.exp(-chi2.ppf(0.95, 1) / 2)
        # the ratio along the profile is the Gaussian one
        np.testing.assert_allclose(ratios, np.exp(-(xs - theta[i]) ** 2 / (2 * cov[i, i])),
                                   rtol=1e-6, atol=1e-9)


# ----------------------------------------------------------------------------- where starts run

def test_starts_run_in_the_dask_workers(executor, tmp_path):
    objective = straight_line(pids=str(tmp_path))
    fitted = fit(objective, starts=6, executor=executor, progress=False)
    assert len(fitted.starts) == 6
    seen = {int(p.name) for p in tmp_path.iterdir()}
    workers = set(executor.worker_pids().values())
    assert seen and seen <= workers and os.getpid() not in seen


def test_an_objective_parallel_inside_runs_its_starts_here(tmp_path):
    base = straight_line()
    objective = InsideObjective(*base.args, pids=str(tmp_path))
    fitted = fit(objective, starts=3, workers=2, progress=False)
    assert {int(p.name) for p in tmp_path.iterdir()} == {os.getpid()}
    np.testing.assert_allclose(fitted.linear, analytic(base)[0], rtol=1e-7)


def test_a_start_that_raises_here_is_reported_as_in_a_worker():
    base = straight_line(bounds=((-10, 10), (-10, 10)))
    objective = InsideObjective(*base.args, raise_above=5.0)
    fitted = fit(objective, starts=8, seed=3, progress=False)
    failed = [s for s in fitted.starts if not s["ok"]]
    assert failed and all(s["message"].startswith("ValueError: x[0] = ")
                          and s["message"].endswith("is out of the model's range")
                          for s in failed)
    np.testing.assert_allclose(fitted.linear, analytic(base)[0], rtol=1e-7)


def test_start_points_the_nominal_first_then_a_seeded_latin_hypercube(executor):
    objective = straight_line(bounds=((-10, 10), (-5, 5)))
    runs = [fit(objective, starts=5, seed=s, executor=executor, progress=False)
            for s in (7, 7, 8)]
    x0 = [np.array(sorted(st["x0"] for st in f.starts)) for f in runs]
    np.testing.assert_array_equal(x0[0], x0[1])
    assert not np.allclose(x0[0], x0[2])
    starts = {st["start"]: np.array(st["x0"]) for st in runs[0].starts}
    np.testing.assert_array_equal(starts[0], [0.5, 0.5])
    sampled = np.array([starts[i] for i in range(1, 5)])
    for j, (low, high) in enumerate(((-10, 10), (-5, 5))):   # one point per stratum
        strata = np.floor((sampled[:, j] - low) / (high - low) * 4).astype(int)
        assert sorted(strata) == [0, 1, 2, 3]


# ----------------------------------------------------------------------------- failures

def test_failed_starts_are_reported_and_the_others_kept(executor, tmp_path):
    objective = straight_line(bounds=((-10, 10), (-10, 10)), fail_above=5.0,
                              raise_above=8.0)
    fitted = fit(objective, starts=12, seed=3, executor=executor, progress=False,
                 out=tmp_path / "fit")
    failed = [s for s in fitted.starts if not s["ok"]]
    ok = [s for s in fitted.starts if s["ok"]]
    assert failed and ok and fitted.starts[: len(ok)] == ok      # failures last
    assert all(s["fval"] == np.inf for s in failed)
    messages = {s["message"] for s in failed}
    assert any("ValueError: x[0] = " in m and "out of the model's range" in m
               for m in messages)
    assert any("non-finite" in m for m in messages)
    np.testing.assert_allclose(fitted.linear, analytic(objective)[0], rtol=1e-7)
    rows = (tmp_path / "fit" / "starts.tsv").read_text().splitlines()
    assert rows[0].split("\t") == ["start", "fval", "evaluations", "wall_s", "status",
                                   "message"]
    assert sum(r.split("\t")[4] == "failed" for r in rows[1:]) == len(failed)
    result = yaml.safe_load((tmp_path / "fit" / "result.yaml").read_text())
    assert result["starts"] == {"total": 12, "failed": len(failed)}


def test_a_start_whose_worker_dies_is_reported_and_the_others_kept():
    objective = straight_line(bounds=((-10, 10), (-10, 10)), die_above=5.0)
    with Executor(workers=1, allowed_failures=0, quiet=True) as ex:
        fitted = fit(objective, starts=6, seed=3, executor=ex, progress=False)
    died = [s for s in fitted.starts if not s["ok"]]
    assert died and all(s["message"] == "the worker running it died every time it was tried "
                        "(killed or out of memory)" for s in died)
    assert len(died) < 6
    np.testing.assert_allclose(fitted.linear, analytic(objective)[0], rtol=1e-7)


def test_all_starts_failing_is_an_error(executor):
    objective = straight_line(bounds=((6, 10), (-10, 10)), nominal=(7, 0), fail_above=5.0)
    with pytest.raises(NetdslError, match=r"all 3 starts failed; start \d+: .*non-finite"):
        fit(objective, starts=3, executor=executor, progress=False)


@pytest.mark.parametrize("options, message", [
    ({"starts": 0}, "--starts 0: must be an integer >= 1"),
    ({"optimizer": "bfgs"}, "--optimizer bfgs: expected one of fides, lbfgsb"),
    ({"seed": -1}, r"--seed -1: must be an integer in 0 \.\. 2\*\*32 - 1"),
    ({"workers": 0}, "--workers 0: must be >= 1"),
])
def test_bad_options_are_errors_naming_them(options, message):
    with pytest.raises(NetdslError, match=message):
        fit(straight_line(), progress=False, **options)


def test_a_problem_estimating_nothing_is_an_error():
    base = straight_line()
    objective = LinearObjective(base.t, base.X[:, :0], base.m, 0.1, ((), (), (), (), ()))
    with pytest.raises(NetdslError, match="nothing to fit: the problem estimates no parameter"):
        fit(objective, progress=False)


@pytest.mark.parametrize("bounds, nominal, message", [
    (((-np.inf, 10), (-10, 10)), (0, 0), r"estimated parameter a: bounds \[-inf, 10\] on its "
     "scale lin: the starts need finite bounds"),
    (((-10, 10), (3, 3)), (0, 3), r"parameter b: bounds \[3, 3\] on its scale lin: the lower "
     "bound must be below the upper"),
    (((-10, 10), (-10, 10)), (0, 11), "parameter b: .*: the nominal value 11 lies outside them"),
])
def test_bounds_that_cannot_start_a_fit_are_errors(bounds, nominal, message):
    with pytest.raises(NetdslError, match=message):
        fit(straight_line(bounds=bounds, nominal=nominal), progress=False)


# ----------------------------------------------------------------------------- files

def test_the_result_files(executor, tmp_path):
    objective = straight_line(scales=("lin", "log10"), bounds=((-10, 10), (-2, 2)),
                              nominal=(0.5, 0.0))
    out = tmp_path / "fit"
    fitted = fit(objective, starts=3, profile=True, executor=executor, progress=False,
                 out=out)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["fit_y.png", "parameters.tsv", "profiles.png", "result.yaml",
                     "starts.tsv", "waterfall.png"]
    assert all((out / n).read_bytes()[:4] == b"\x89PNG" for n in names if n.endswith(".png"))
    table = [r.split("\t") for r in (out / "parameters.tsv").read_text().splitlines()]
    assert table[0] == ["parameterId", "parameterScale", "estimate", "value", "lower",
                        "upper", "method"]
    assert [r[:2] for r in table[1:]] == [["a", "lin"], ["b", "log10"]]
    b = [float(v) for v in table[2][2:6]]
    assert b[0] == fitted.x[1] and b[1] == fitted.linear[1] == pytest.approx(10 ** b[0])
    assert (b[2], b[3]) == fitted.intervals["b"] and b[2] < b[1] < b[3]
    assert table[2][6] == "profile"
    result = yaml.safe_load((out / "result.yaml").read_text())
    assert result["fval"] == fitted.fval and result["llh"] == fitted.llh
    assert result["chi2"] == fitted.chi2
    assert result["parameters"]["b"] == {"scale": "log10", "estimate": fitted.x[1],
                                         "value": fitted.linear[1],
                                         "lower": fitted.intervals["b"][0],
                                         "upper": fitted.intervals["b"][1]}
    assert result["optimizer"] == "fides" and result["seed"] == 0
    assert result["fevals"] == fitted.fevals and result["interval_method"] == "profile"
    # a rerun is refused without overwrite; with it the files are replaced (profiles.png
    # removed)
    with pytest.raises(NetdslError, match="it holds the results of an earlier fit"):
        fit(objective, starts=2, executor=executor, progress=False, out=out, overwrite=False)
    fit(objective, starts=2, executor=executor, progress=False, out=out, overwrite=True)
    assert not (out / "profiles.png").exists() and not (out / ".fit.partial").exists()
    assert "\tfisher" in (out / "parameters.tsv").read_text()


@pytest.mark.parametrize("name, text", [
    ("parameters.tsv", "parameterId\tparameterScale\tlowerBound\tupperBound\n"),
    ("result.yaml", "chi2: 1.0\nllh: -3.0\n"),
])
def test_a_file_a_fit_did_not_write_is_never_replaced(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    with pytest.raises(NetdslError, match=f"{name}: error: refusing to replace: it is not a "
                       "file of an earlier fit"):
        fit(straight_line(), starts=1, progress=False, out=tmp_path)
    assert (tmp_path / name).read_text() == text


def test_a_folder_of_another_command_is_refused(tmp_path):
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(NetdslError, match="not an output folder for netdsl fit"):
        fit(straight_line(), starts=1, progress=False, out=tmp_path)
