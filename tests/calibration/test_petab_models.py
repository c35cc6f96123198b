"""The model of a PEtab problem: a netdsl .net file named in sbml_files, and prescribed
(boundary) species that conditions override."""

from __future__ import annotations

import numpy as np
import pytest

from netdsl.calibration.petab import load_objective, simulate_problem
from tests.calibration.test_petab_problems import (central_differences, closed_form_b,
                                                   parameter, write_problem)

CONVERSION_NET = """
species A [init = a0], B
param a0 = 2
param k1 = 0.5
param k2 = 0.2
A -> B @ k1
B -> A @ k2
"""


def test_a_net_model_in_sbml_files(tmp_path):
    path = write_problem(
        tmp_path, CONVERSION_NET, model_name="model.net",
        conditions=[dict(conditionId="c0", k2=0.2), dict(conditionId="c1", k2="k2_c1")],
        observables=[dict(observableId="obsB", observableFormula="B", noiseFormula="0.1")],
        measurements=[dict(observableId="obsB", simulationConditionId=c, time=t, measurement=m)
                      for c in ("c0", "c1") for t, m in ((0.5, 0.35), (4.0, 1.3))],
        parameters=[parameter("k1", 0.5), parameter("k2_c1", 0.3), parameter("a0", 2.0)])
    objective = load_objective(path)
    table = objective.simulation_table(objective.estimated.nominal)
    np.testing.assert_allclose(
        table["simulation"], np.concatenate([closed_form_b(np.array([0.5, 4.0]), 0.5, 0.2),
                                             closed_form_b(np.array([0.5, 4.0]), 0.5, 0.3)]),
        rtol=1e-7)
    x = objective.estimated.nominal + 0.1
    np.testing.assert_allclose(objective.value_and_gradient(x)[1],
                               central_differences(objective, x), rtol=1e-5)
    result = simulate_problem(path, tmp_path / "out")
    assert result["llh"] == pytest.approx(objective.llh_chi2(objective.estimated.nominal)[0],
                                          rel=1e-10)


BOUNDARY = """
model boundary
  compartment cell = 1
  species S in cell = 1; species P in cell = 0
  $S = 1
  J1: S -> P; k1*S
  J2: P -> ; k2*P
  k1 = 0.5; k2 = 0.3
end"""


def test_a_boundary_species_set_by_conditions(tmp_path):
    """S is a boundary species (a prescribed input in netdsl): its value from a number, from
    an estimated parameter, and its own initial value where the condition leaves it NaN."""
    path = write_problem(
        tmp_path, BOUNDARY,
        conditions=[dict(conditionId="c0", S=np.nan), dict(conditionId="c1", S=2.0),
                    dict(conditionId="c2", S="S_level")],
        observables=[dict(observableId="obsP", observableFormula="P", noiseFormula="0.1")],
        measurements=[dict(observableId="obsP", simulationConditionId=c, time=t,
                           measurement=m) for c in ("c0", "c1", "c2")
                      for t, m in ((1.0, 0.5), (3.0, 1.0))],
        parameters=[parameter("k1", 0.5), parameter("k2", 0.3), parameter("S_level", 3.0)])
    objective = load_objective(path)
    table = objective.simulation_table(objective.estimated.nominal)
    k1, k2, t = 0.5, 0.3, np.array([1.0, 3.0])
    p = k1 / k2 * (1 - np.exp(-k2 * t))           # P(t) per unit S
    np.testing.assert_allclose(table["simulation"], np.concatenate([p, 2 * p, 3 * p]),
                               rtol=1e-7)
    x = objective.estimated.nominal - 0.1
    np.testing.assert_allclose(objective.value_and_gradient(x)[1],
                               central_differences(objective, x), rtol=1e-5)


TIMED = """
model timed
  compartment cell = 1
  species A in cell = 0
  J0: -> A; k0*time
  J1: A -> ; k1*A
  k0 = 1; k1 = 0.5
end"""


def test_time_in_rates_and_observables_against_libroadrunner(tmp_path):
    import roadrunner
    path = write_problem(
        tmp_path, TIMED, conditions=[dict(conditionId="c0")],
        observables=[dict(observableId="obsA", observableFormula="A + 0.1 * time",
                          noiseFormula="0.1", noiseDistribution="laplace")],
        measurements=[dict(observableId="obsA", simulationConditionId="c0", time=t,
                           measurement=m) for t, m in ((1.0, 0.5), (2.0, 1.5), (4.0, 3.0))],
        parameters=[parameter("k0", 1.0), parameter("k1", 0.5)])
    objective = load_objective(path)
    table = objective.simulation_table(objective.estimated.nominal)
    rr = roadrunner.RoadRunner(str(tmp_path / "model.xml"))
    rr.integrator.relative_tolerance, rr.integrator.absolute_tolerance = 1e-10, 1e-12
    a = rr.simulate(times=[0.0, 1.0, 2.0, 4.0], selections=["A"])[1:, 0]
    np.testing.assert_allclose(table["simulation"], a + 0.1 * np.array([1.0, 2.0, 4.0]),
                               rtol=1e-6)
    x = objective.estimated.nominal + 0.05
    np.testing.assert_allclose(objective.value_and_gradient(x)[1],
                               central_differences(objective, x), rtol=1e-5)
    assert objective.fisher(x) is None              # laplace noise has no Gauss-Newton FIM


def test_an_estimated_compartment_size(tmp_path):
    """A kinetic law is an amount rate: with the compartment set from an estimated parameter
    V, B follows the conversion at rates k1/V and k2/V."""
    from tests.calibration.test_petab_problems import CONVERSION
    path = write_problem(
        tmp_path, CONVERSION,
        conditions=[dict(conditionId="c0", cell="V"), dict(conditionId="c1", cell=1.0)],
        observables=[dict(observableId="obsB", observableFormula="B", noiseFormula="0.1")],
        measurements=[dict(observableId="obsB", simulationConditionId=c, time=t,
                           measurement=m) for c in ("c0", "c1")
                      for t, m in ((0.5, 0.35), (4.0, 1.3))],
        parameters=[parameter("k1", 0.5), parameter("k2", 0.2), parameter("V", 2.0)])
    objective = load_objective(path)
    table = objective.simulation_table(objective.estimated.nominal)
    t = np.array([0.5, 4.0])
    np.testing.assert_allclose(table["simulation"],
                               np.concatenate([closed_form_b(t, 0.25, 0.1),
                                               closed_form_b(t, 0.5, 0.2)]), rtol=1e-7)
    x = objective.estimated.nominal + 0.1
    np.testing.assert_allclose(objective.value_and_gradient(x)[1],
                               central_differences(objective, x, h=1e-4), rtol=1e-5)
