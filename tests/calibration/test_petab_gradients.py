"""Gradients of PEtab objectives against central differences, feature by feature, and their
llh/chi2 against petab's own."""

from __future__ import annotations

import numpy as np
import pytest

from netdsl.calibration.petab import load_objective, simulate_problem
from tests.calibration.test_petab_problems import central_differences, parameter, write_problem

RICH = """
model rich
  compartment cell = 1
  species A in cell; species B in cell = 0
  A = a0
  J1: A -> B; k1*A
  J2: B -> A; k2*B
  J3: B -> ; k3*B
  total := A + B
  a0 = 2; k1 = 0.5; k2 = 0.2; k3 = 0.1
end"""


def rich_problem(folder, state_noise: bool = True):
    """Several conditions overriding a parameter (number, estimated id), a species (number,
    estimated id) and the compartment; observables of species and an assignment rule with
    per-row observable and noise parameters (numbers and ids, time-point specific),
    replicates, a state-dependent noise formula, log/log10 transformations, laplace noise,
    every prior type. petab's llh does not evaluate a noise formula of states: without
    state_noise obsB's noise is sigma_B alone."""
    conditions = [dict(conditionId="c0", k2=0.2, A=np.nan, cell=1.0, B=np.nan),
                  dict(conditionId="c1", k2="k2_c1", A="A_init", cell=1.0, B=np.nan),
                  dict(conditionId="c2", k2=0.3, A=np.nan, cell=2.0, B=0.5)]
    observables = [
        dict(observableId="obsA", observableFormula="observableParameter1_obsA * A + "
             "observableParameter2_obsA", noiseFormula="noiseParameter1_obsA",
             observableTransformation="lin", noiseDistribution="normal"),
        dict(observableId="obsB", observableFormula="B + offset",
             noiseFormula="sigma_B * (1 + 0.1 * B)" if state_noise else "sigma_B",
             observableTransformation="log",
             noiseDistribution="normal"),
        dict(observableId="obsC", observableFormula="A / (A + B)",
             noiseFormula="noiseParameter1_obsC", observableTransformation="log10",
             noiseDistribution="laplace"),
        dict(observableId="obsT", observableFormula="scale_A * total",
             noiseFormula="0.2", observableTransformation="lin", noiseDistribution="laplace"),
    ]
    rows = []
    rng = np.random.default_rng(3)
    for cond in ("c0", "c1", "c2"):
        for t in (0.5, 1.0, 1.0, 3.0):
            rows.append(dict(observableId="obsA", simulationConditionId=cond, time=t,
                             measurement=rng.uniform(0.5, 2.0),
                             observableParameters="scale_A;0.1" if t < 2 else
                             "scale_A;offset_c1", noiseParameters="sd_A" if t < 2 else 0.2))
            rows.append(dict(observableId="obsB", simulationConditionId=cond, time=t,
                             measurement=rng.uniform(0.2, 1.0), observableParameters="",
                             noiseParameters=""))
            rows.append(dict(observableId="obsC", simulationConditionId=cond, time=t,
                             measurement=rng.uniform(0.3, 0.9), observableParameters="",
                             noiseParameters="sd_C"))
            rows.append(dict(observableId="obsT", simulationConditionId=cond, time=t,
                             measurement=rng.uniform(1.0, 2.0), observableParameters="",
                             noiseParameters=""))
    prior = dict(objectivePriorType="", objectivePriorParameters="")

    def p(pid, nominal, scale, kind="", args="", **bounds):
        return parameter(pid, nominal, scale, objectivePriorType=kind,
                         objectivePriorParameters=args, **bounds)
    parameters = [
        p("k1", 0.5, "log10", "parameterScaleNormal", "-0.3;0.5"),
        p("k2_c1", 0.25, "log", "logLaplace", "-1.5;0.7"),
        p("k3", 0.1, "lin", "normal", "0.1;0.05", lower=0.0, upper=5.0),
        p("a0", 2.0, "lin", "uniform", "0.5;5", lower=0.1, upper=10.0),
        p("A_init", 1.5, "log10", "parameterScaleUniform", "-1;1"),
        p("scale_A", 1.2, "lin", "laplace", "1;0.5", lower=0.1, upper=10.0),
        p("offset_c1", 0.05, "lin", "parameterScaleLaplace", "0;0.1", lower=-1.0, upper=1.0),
        p("sd_A", 0.15, "log10", "logNormal", "-2;1"),
        p("sigma_B", 0.2, "log"),
        p("sd_C", 0.1, "lin", lower=0.01, upper=1.0),
        dict(parameter("offset", 0.05, "lin", lower=0, upper=1, estimate=0), **prior),
    ]
    return write_problem(folder, RICH, conditions=conditions, observables=observables,
                         measurements=rows, parameters=parameters)


@pytest.fixture(scope="module")
def rich(tmp_path_factory):
    path = rich_problem(tmp_path_factory.mktemp("rich"))
    return path, load_objective(path)


def test_rich_problem_gradient_against_central_differences(rich):
    _, objective = rich
    x = objective.estimated.nominal + 0.05 * np.sin(np.arange(objective.estimated.nominal.size) + 1)
    f, g = objective.value_and_gradient(x)
    assert np.isfinite(f)
    np.testing.assert_allclose(g, central_differences(objective, x, h=1e-5), rtol=1e-5,
                               atol=1e-6 * np.abs(g).max())


def test_rich_problem_llh_and_chi2_equal_petabs(tmp_path):
    path = rich_problem(tmp_path / "p", state_noise=False)
    objective = load_objective(path)
    result = simulate_problem(path, tmp_path / "out")
    llh, chi2 = objective.llh_chi2(objective.estimated.nominal)
    assert llh == pytest.approx(result["llh"], rel=1e-10)
    assert chi2 == pytest.approx(result["chi2"], rel=1e-10)


def test_rich_problem_priors_are_the_densities(rich):
    from scipy import stats
    _, objective = rich
    x = objective.estimated.nominal
    lin = objective.estimated.linear(x)
    names = objective.estimated.names
    v = dict(zip(names, lin))
    s = dict(zip(names, x))
    expected = -(stats.norm(-0.3, 0.5).logpdf(s["k1"])
                 + stats.laplace(-1.5, 0.7).logpdf(np.log(v["k2_c1"])) - np.log(v["k2_c1"])
                 + stats.norm(0.1, 0.05).logpdf(v["k3"]) + stats.uniform(0.5, 4.5).logpdf(v["a0"])
                 + stats.uniform(-1, 2).logpdf(s["A_init"])
                 + stats.laplace(1, 0.5).logpdf(v["scale_A"])
                 + stats.laplace(0, 0.1).logpdf(s["offset_c1"])
                 + stats.lognorm(1, scale=np.exp(-2)).logpdf(v["sd_A"]))
    assert objective(x) + objective.llh_chi2(x)[0] == pytest.approx(expected, rel=1e-6)


def test_rich_problem_simulations_match_libroadrunner(rich):
    import roadrunner
    path, objective = rich
    table = objective.simulation_table(objective.estimated.nominal)
    sbml = (path.parent / "model.xml").read_text()
    # init(A) first: setting an initial value resets the parameters in libroadrunner
    for cond, sets in (("c0", {"k2": 0.2}), ("c1", {"init(A)": 1.5, "k2": 0.25})):
        rr = roadrunner.RoadRunner(sbml)
        rr.integrator.relative_tolerance, rr.integrator.absolute_tolerance = 1e-10, 1e-12
        for key, value in sets.items():
            rr[key] = value
        times = [0.0, 0.5, 1.0, 3.0]
        out = rr.simulate(times=times, selections=["time", "A", "B", "total"])
        rows = table[table["simulationConditionId"] == cond]
        for _, row in rows.iterrows():
            k = times.index(row["time"])
            A, B, total = out[k, 1], out[k, 2], out[k, 3]
            expected = {"obsA": 1.2 * A + (0.1 if row["time"] < 2 else 0.05),
                        "obsB": B + 0.05, "obsC": A / (A + B), "obsT": 1.2 * total}
            assert row["simulation"] == pytest.approx(expected[row["observableId"]],
                                                      rel=1e-6)


def test_fisher_is_the_gauss_newton_matrix_of_the_residuals(tmp_path):
    """Normal noise with fixed sigma on the linear scale: FIM = J^T J of the weighted
    residuals (central differences of the simulation table)."""
    from tests.calibration.test_petab_problems import thin_problem
    objective = load_objective(thin_problem(tmp_path))
    x = objective.estimated.nominal
    h = 1e-5
    J = np.array([(objective.simulation_table(x + e)["simulation"].to_numpy()
                   - objective.simulation_table(x - e)["simulation"].to_numpy()) / (2 * h)
                  for e in np.eye(x.size) * h]).T / 0.1
    np.testing.assert_allclose(objective.fisher(x), J.T @ J, rtol=1e-5)
