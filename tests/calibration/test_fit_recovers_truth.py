"""A synthetic problem of our own fitted back to its true parameters: a receptor network,
noisy data (made by libroadrunner, an independent simulator) on two conditions that start
from a pre-equilibrated steady state, the noise level estimated too."""

from __future__ import annotations

import numpy as np
import pytest
import roadrunner

import netdsl
from tests.calibration.test_petab_problems import parameter, sbml_of, write_problem

RECEPTOR = """
model receptor
  compartment cell = 1
  species R in cell = 1; species C in cell = 0
  J0: -> R; ksyn
  J1: R -> ; kdeg*R
  J2: R -> C; kon*L*R
  J3: C -> R; koff*C
  ksyn = 1; kdeg = 1; kon = 1; koff = 1; L = 0
end"""
TRUTH = {"ksyn": 0.3, "kdeg": 0.6, "kon": 2.0, "koff": 0.5, "sigma": 0.02}
LIGAND = {"low": 0.5, "high": 2.0}
TIMES = np.linspace(0.0, 10.0, 11)


def synthetic_data(seed: int = 3) -> list[dict]:
    """R and C after a pre-equilibration at L = 0, at L = 0.5 and 2, with normal noise."""
    rr = roadrunner.RoadRunner(sbml_of(RECEPTOR))
    rr.integrator.relative_tolerance, rr.integrator.absolute_tolerance = 1e-10, 1e-12
    rng = np.random.default_rng(seed)
    rows = []
    for condition, ligand in LIGAND.items():
        rr.resetAll()
        for name in ("ksyn", "kdeg", "kon", "koff"):
            rr[name] = TRUTH[name]
        rr["L"] = 0.0
        rr.simulate(0, 1000, 2)                       # the steady state at L = 0
        rr["L"] = ligand
        run = rr.simulate(0, TIMES[-1], len(TIMES), selections=["time", "[R]", "[C]"])
        for species in ("R", "C"):
            for t, value in zip(run["time"], run[f"[{species}]"]):
                rows.append(dict(observableId=f"obs{species}", simulationConditionId=condition,
                                 preequilibrationConditionId="pre", time=t,
                                 measurement=value + TRUTH["sigma"] * rng.standard_normal(),
                                 noiseParameters="sigma"))
    return rows


def receptor_problem(folder):
    conditions = [dict(conditionId="pre", L=0.0)]
    conditions += [dict(conditionId=c, L=v) for c, v in LIGAND.items()]
    observables = [dict(observableId=f"obs{s}", observableFormula=s,
                        noiseFormula=f"noiseParameter1_obs{s}") for s in ("R", "C")]
    parameters = [parameter(k, 1.0, lower=1e-2, upper=1e2) for k in ("ksyn", "kdeg", "kon",
                                                                    "koff")]
    parameters.append(parameter("sigma", 0.1, lower=1e-3, upper=1.0))
    return write_problem(folder, RECEPTOR, conditions=conditions, observables=observables,
                         measurements=synthetic_data(), parameters=parameters)


@pytest.mark.slow
def test_a_fit_recovers_the_true_parameters_inside_its_intervals(tmp_path):
    problem = receptor_problem(tmp_path)
    fitted = netdsl.fit(problem, starts=6, seed=0, workers=1, out=tmp_path / "fit")
    estimate = dict(zip(fitted.names, fitted.linear))
    for name, true in TRUTH.items():
        low, high = fitted.intervals[name]
        assert low < true < high, (name, true, low, estimate[name], high)
        assert estimate[name] == pytest.approx(true, rel=0.15)
    # the optimum is at least as good as the truth, and several starts found it
    with netdsl.load_objective(problem) as objective:
        at_truth = objective(np.log10([TRUTH[n] for n in fitted.names]))
    assert fitted.fval <= at_truth + 1e-6
    assert np.sum(fitted.fvals <= fitted.fval + 1e-3) >= 3
    assert fitted.interval_method == "fisher"
