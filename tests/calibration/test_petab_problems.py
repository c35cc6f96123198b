"""PEtab problems built by the tests (SBML from antimony, tables with pandas), and the reading
and refusals of netdsl's PEtab support (``netdsl.calibration.petab``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from netdsl.calibration.petab import load_objective

CONVERSION = """
model conversion
  compartment cell = 1
  species A in cell = 2; species B in cell = 0
  J1: A -> B; k1*A
  J2: B -> A; k2*B
  k1 = 0.5; k2 = 0.2
end"""


def sbml_of(antimony_text: str) -> str:
    import antimony
    antimony.clearPreviousLoads()
    if antimony.loadAntimonyString(antimony_text) < 0:
        raise AssertionError(antimony.getLastError())
    return antimony.getSBMLString(antimony.getMainModuleName())


def write_problem(folder: Path, model: str, *, conditions, observables, measurements,
                  parameters, model_name: str = "model.xml") -> Path:
    """problem.yaml and its files in folder; model is antimony text (or .net text when
    model_name ends with .net); the tables are lists of row dicts."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / model_name).write_text(model if model_name.endswith(".net") else sbml_of(model))
    for name, rows in (("conditions", conditions), ("observables", observables),
                       ("measurements", measurements), ("parameters", parameters)):
        pd.DataFrame(rows).to_csv(folder / f"{name}.tsv", sep="\t", index=False)
    config = {"format_version": 1, "parameter_file": "parameters.tsv",
              "problems": [{"sbml_files": [model_name], "condition_files": ["conditions.tsv"],
                            "measurement_files": ["measurements.tsv"],
                            "observable_files": ["observables.tsv"]}]}
    (folder / "problem.yaml").write_text(yaml.safe_dump(config))
    return folder / "problem.yaml"


def parameter(pid, nominal, scale="log10", lower=1e-3, upper=1e3, estimate=1, **extra):
    return dict(parameterId=pid, parameterScale=scale, lowerBound=lower, upperBound=upper,
                nominalValue=nominal, estimate=estimate, **extra)


def thin_problem(folder: Path) -> Path:
    """One condition, normal noise on the linear scale, two estimated rates."""
    return write_problem(
        folder, CONVERSION, conditions=[{"conditionId": "c0"}],
        observables=[dict(observableId="obsB", observableFormula="B", noiseFormula="0.1")],
        measurements=[dict(observableId="obsB", simulationConditionId="c0", time=t,
                           measurement=m) for t, m in ((0.5, 0.35), (1.0, 0.6), (4.0, 1.3))],
        parameters=[parameter("k1", 0.5), parameter("k2", 0.2)])


def central_differences(objective, x, h=1e-5) -> np.ndarray:
    out = np.zeros(len(x))
    for k in range(len(x)):
        e = np.zeros(len(x))
        e[k] = h
        out[k] = (objective(x + e) - objective(x - e)) / (2 * h)
    return out


def closed_form_b(t, k1, k2, a0=2.0):
    """B(t) of A <-> B from A = a0, B = 0."""
    return a0 * k1 / (k1 + k2) * (1 - np.exp(-(k1 + k2) * t))


def test_thin_problem_value_matches_the_closed_form(tmp_path):
    objective = load_objective(thin_problem(tmp_path))
    assert objective.estimated.names == ("k1", "k2")
    np.testing.assert_allclose(objective.estimated.nominal, np.log10([0.5, 0.2]))
    table = objective.simulation_table(objective.estimated.nominal)
    assert list(table.columns) == ["observableId", "simulationConditionId", "time",
                                   "measurement", "simulation"]
    np.testing.assert_array_equal(table["measurement"], [0.35, 0.6, 1.3])
    expected = closed_form_b(np.array([0.5, 1.0, 4.0]), 0.5, 0.2)
    np.testing.assert_allclose(table["simulation"], expected, rtol=1e-7)
    r = (expected - [0.35, 0.6, 1.3]) / 0.1
    llh, chi2 = objective.llh_chi2(objective.estimated.nominal)
    assert chi2 == pytest.approx(np.sum(r ** 2), rel=1e-6)
    assert llh == pytest.approx(-np.sum(0.5 * np.log(2 * np.pi * 0.01) + 0.5 * r ** 2),
                                rel=1e-7)


def test_thin_problem_gradient_against_central_differences(tmp_path):
    objective = load_objective(thin_problem(tmp_path))
    x = objective.estimated.nominal + np.array([0.1, -0.2])
    f, g = objective.value_and_gradient(x)
    assert f == pytest.approx(objective(x), rel=1e-6)
    np.testing.assert_allclose(g, central_differences(objective, x), rtol=1e-5)


def test_objective_pickles_by_rebuilding_from_its_file(tmp_path):
    import pickle
    objective = load_objective(thin_problem(tmp_path), rtol=1e-9, atol=1e-12)
    again = pickle.loads(pickle.dumps(objective))
    assert (again.rtol, again.atol) == (1e-9, 1e-12)
    x = objective.estimated.nominal
    assert again(x) == objective(x)
    import copy
    assert copy.deepcopy(objective) is objective


def test_no_simulation_at_x_is_infinite(tmp_path):
    """A simulation the noise model cannot take (log of a negative value) makes the objective
    +inf with a NaN gradient and FIM, so an optimiser steps back."""
    path = thin_problem(tmp_path)
    observables = path.parent / "observables.tsv"
    df = pd.read_csv(observables, sep="\t")
    df["observableFormula"], df["observableTransformation"] = "B - 0.5", "log"
    df.to_csv(observables, sep="\t", index=False)
    objective = load_objective(path)
    x = objective.estimated.nominal
    assert objective(x) == np.inf
    f, g = objective.value_and_gradient(x)
    assert f == np.inf and np.isnan(g).all()
    assert np.isnan(objective.fisher(x)).all()
