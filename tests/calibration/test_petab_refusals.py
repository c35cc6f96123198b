"""What netdsl refuses in a PEtab problem: exit status 2 and one located message through
``netdsl simulate PROBLEM.yaml`` (never a traceback)."""

from __future__ import annotations

import pandas as pd
import pytest
import yaml

from netdsl.cli.main import main
from tests.calibration.test_petab_problems import CONVERSION, sbml_of, thin_problem


def edit_table(path, name: str, change) -> None:
    file = path.parent / f"{name}.tsv"
    df = pd.read_csv(file, sep="\t", dtype=str, keep_default_na=False)
    change(df)
    df.to_csv(file, sep="\t", index=False)


def edit_yaml(path, change) -> None:
    config = yaml.safe_load(path.read_text())
    change(config)
    path.write_text(yaml.safe_dump(config))


def refused(path, tmp_path, capsys) -> str:
    status = main(["simulate", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2, err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "simulations.tsv").exists()
    return err.strip().splitlines()[0]


def set_cell(row: int, column: str, value: str):
    def change(df):
        df.loc[row, column] = value
    return change


def with_events(path):
    text = CONVERSION.replace("  k1 = 0.5;", "  E1: at time > 1: A = 2;\n  k1 = 0.5;")
    (path.parent / "model.xml").write_text(sbml_of(text))


def two_models(path):
    (path.parent / "other.xml").write_text(sbml_of(CONVERSION))
    edit_yaml(path, lambda c: c["problems"][0].update(sbml_files=["model.xml", "other.xml"]))


def pysb_model(path):
    edit_yaml(path, lambda c: c["problems"][0].update(
        model_files={"m": {"location": "model.py", "language": "pysb"}}))


def netflux_model(path):
    (path.parent / "model.xml").write_text("<?xml version='1.0'?>\n<notsbml/>\n")


CASES = {
    "extension": (lambda p: edit_yaml(p, lambda c: c.update(extensions={"sciml": {}})),
                  "problem.yaml: error: extensions: PEtab extensions (sciml) are not "
                  "supported"),
    "v2": (lambda p: edit_yaml(p, lambda c: c.update(format_version="2.0.0")),
           "problem.yaml: error: format_version 2.0.0: netdsl reads PEtab v1 problems"),
    "events": (with_events, "model.xml: error: unsupported SBML: event"),
    "two models": (two_models, "problem.yaml: error: problems[0].sbml_files: netdsl takes "
                               "exactly one model, found 2"),
    "pysb": (pysb_model, "problem.yaml: error: problems[0].model_files: a model in language "
                         "'pysb'"),
    "not sbml": (netflux_model, "model.xml:2:1: error: an XML file that is not SBML"),
    "missing column": (lambda p: edit_table(p, "measurements",
                                            lambda df: df.drop(columns=["time"], inplace=True)),
                       "measurements.tsv:1: error: the measurement table has no column "
                       "'time'"),
    "unknown observable": (lambda p: edit_table(p, "measurements",
                                                set_cell(1, "observableId", "obsX")),
                           "measurements.tsv:3: error: observableId 'obsX' is not in the "
                           "observable table"),
    "unknown condition": (lambda p: edit_table(p, "measurements",
                                               set_cell(2, "simulationConditionId", "c9")),
                          "measurements.tsv:4: error: simulationConditionId 'c9' is not in "
                          "the condition table"),
    "log of zero": (lambda p: (edit_table(p, "observables", lambda df: df.insert(
        3, "observableTransformation", "log")), edit_table(p, "measurements",
                                                           set_cell(0, "measurement", "0"))),
                    "measurements.tsv:2: error: measurement 0 of observable 'obsB' is not "
                    "positive, but the observable has a log transformation"),
    "bad scale": (lambda p: edit_table(p, "parameters", set_cell(1, "parameterScale", "ln")),
                  "parameters.tsv:3: error: parameter 'k2': parameterScale 'ln' is not one "
                  "of lin, log, log10"),
    "bad bounds": (lambda p: edit_table(p, "parameters", set_cell(0, "upperBound", "1e-4")),
                   "parameters.tsv:2: error: parameter 'k1': bounds [0.001, 1e-4] must be "
                   "numbers with lowerBound < upperBound"),
    "log bound": (lambda p: edit_table(p, "parameters", set_cell(0, "lowerBound", "0")),
                  "parameters.tsv:2: error: parameter 'k1': lowerBound 0 must be positive on "
                  "the log10 scale"),
    "lint": (lambda p: edit_table(p, "observables", set_cell(0, "observableFormula", "B*foo")),
             "problem.yaml: error: petab lint: Missing parameter(s) in the model or the "
             "parameters table: {'foo'}"),
    "lint raising": (lambda p: edit_table(p, "observables", lambda df: df.insert(
        3, "noiseDistribution", "gauss")), "problem.yaml: error: petab lint: ValueError: "
        "Unrecognized noise distribution in observable table: gauss."),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_refusal(case, tmp_path, capsys):
    change, message = CASES[case]
    path = thin_problem(tmp_path / "p")
    change(path)
    line = refused(path, tmp_path, capsys)
    assert message in line


def test_lint_error_is_the_first_with_the_count_of_the_rest(tmp_path, capsys):
    path = thin_problem(tmp_path / "p")
    edit_table(path, "observables", set_cell(0, "observableFormula", "B*foo"))
    edit_table(path, "conditions", lambda df: df.insert(1, "nonexistent", "1"))
    line = refused(path, tmp_path, capsys)
    assert line == (f"{path}: error: petab lint: Condition table contains column for unknown "
                    "entity 'nonexistent'. (and 1 more)")


def test_non_positive_simulation_under_log_names_the_row(tmp_path, capsys):
    path = thin_problem(tmp_path / "p")
    edit_table(path, "observables", lambda df: df.insert(3, "observableTransformation", "log"))
    edit_table(path, "observables", set_cell(0, "observableFormula", "B - 0.5"))
    line = refused(path, tmp_path, capsys)
    assert line.startswith(f"{path.parent / 'measurements.tsv'}:2: error: observable 'obsB' "
                           "at time 0.5: simulation ")
    assert line.endswith("is not positive (a log transformation)")


DERIVED = CONVERSION.replace("k1 = 0.5; k2 = 0.2", "k1 = 0.5; k2 := 0.4*k1; k4 = 2*k1")


@pytest.mark.parametrize("change, message", [
    (lambda p: edit_table(p, "conditions", lambda df: df.insert(1, "k2", "0.3")),
     "error: column 'k2' of the condition table: 'k2' is defined by an expression in the "
     "model (an assignment), so a condition cannot set it"),
    (lambda p: edit_table(p, "parameters", set_cell(1, "parameterId", "k4")),
     "error: estimated parameter(s) k4 reach no rate, initial value or formula: the model "
     "defines them by an expression"),
])
def test_parameters_the_model_defines_by_expressions(tmp_path, capsys, change, message):
    path = thin_problem(tmp_path / "p")
    (path.parent / "model.xml").write_text(sbml_of(DERIVED))
    change(path)
    if "k4" not in (path.parent / "parameters.tsv").read_text():
        edit_table(path, "parameters", lambda df: df.drop(index=1, inplace=True))
    assert message in refused(path, tmp_path, capsys)


def test_a_problem_file_that_does_not_exist(tmp_path, capsys):
    line = refused(tmp_path / "nothing.yaml", tmp_path, capsys)
    assert line == f"{tmp_path / 'nothing.yaml'}: error: cannot read the PEtab problem: No such " \
                   "file or directory"
