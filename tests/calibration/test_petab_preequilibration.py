"""Pre-equilibration (states carried over, species the simulation condition sets
reinitialised) and steady-state measurements (time inf) of PEtab problems."""

from __future__ import annotations

import numpy as np
import pytest

from netdsl.calibration.petab import load_objective, simulate_problem
from tests.calibration.test_petab_problems import central_differences, parameter, write_problem

PRODUCTION = """
model production
  compartment cell = 1
  species A in cell = 1; species B in cell = 0
  J0: -> A; u*kin
  J1: A -> B; k1*A
  J2: B -> ; k2*B
  u = 1; kin = 1; k1 = 0.5; k2 = 0.2
end"""


def production_problem(folder, k1_pre="k1_est", k1_sim="k1_est"):
    """Pre-equilibration at u = 1, then u = 3 (stim) or u = u2 with B reset to 0 (stim2);
    k1 of each condition as given (a parameter id)."""
    conditions = [dict(conditionId="pre", u=1.0, B=np.nan, k1=k1_pre),
                  dict(conditionId="stim", u=3.0, B=np.nan, k1=k1_sim),
                  dict(conditionId="stim2", u="u2", B=0.0, k1=k1_sim)]
    rows = [dict(observableId="obsB", simulationConditionId=c, preequilibrationConditionId="pre",
                 time=t, measurement=m) for c in ("stim", "stim2")
            for t, m in ((0.0, 4.0), (1.0, 5.0), (5.0, 8.0), (np.inf, 12.0))]
    rows += [dict(observableId="obsA", simulationConditionId="stim",
                  preequilibrationConditionId="", time=t, measurement=m)
             for t, m in ((0.0, 1.0), (2.0, 3.0))]
    parameters = [parameter("kin", 1.0), parameter("k2", 0.2), parameter("u2", 2.0)]
    parameters += [parameter(k, v) for k, v in (("k1_est", 0.5), ("k1_pre", 0.4),
                                                ("k1_sim", 0.6))
                   if k in (k1_pre, k1_sim)]
    return write_problem(
        folder, PRODUCTION, conditions=conditions,
        observables=[dict(observableId="obsB", observableFormula="B", noiseFormula="0.5"),
                     dict(observableId="obsA", observableFormula="A", noiseFormula="0.5")],
        measurements=rows, parameters=parameters)


def test_preequilibrated_simulations_start_from_the_steady_state(tmp_path):
    objective = load_objective(production_problem(tmp_path))
    table = objective.simulation_table(objective.estimated.nominal)
    b = table["simulation"].to_numpy()
    # B* = u kin / k2: 5 after the pre-equilibration, 15 (u = 3) and 10 (u = 2) at inf
    np.testing.assert_allclose(b[[0, 3, 4, 7]], [5.0, 15.0, 0.0, 10.0], rtol=1e-7)
    # without pre-equilibration A starts at its initial value 1
    assert b[8] == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("k1_pre, k1_sim", [("k1_est", "k1_est"), ("k1_pre", "k1_sim")])
def test_preequilibration_gradient_against_central_differences(tmp_path, k1_pre, k1_sim):
    """The same estimated k1 in both conditions (the sensitivities carry over) and
    different ones (the initial sensitivities as their own columns)."""
    objective = load_objective(production_problem(tmp_path, k1_pre, k1_sim))
    assert objective.simulator.general == (k1_pre != k1_sim)
    x = objective.estimated.nominal + 0.1
    _, g = objective.value_and_gradient(x)
    np.testing.assert_allclose(g, central_differences(objective, x), rtol=1e-5)


def test_preequilibration_llh_equals_petabs(tmp_path):
    path = production_problem(tmp_path / "p")
    result = simulate_problem(path, tmp_path / "out")
    objective = load_objective(path)
    llh, chi2 = objective.llh_chi2(objective.estimated.nominal)
    assert llh == pytest.approx(result["llh"], rel=1e-10)
    assert chi2 == pytest.approx(result["chi2"], rel=1e-10)
