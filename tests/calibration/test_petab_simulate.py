"""``netdsl simulate PROBLEM.yaml --out DIR`` and ``simulate_problem``: the simulation table,
chi2 and llh as petab computes them, refusals with exit status 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import petab.v1 as petab
import pytest
import yaml

from netdsl.calibration.petab import load_objective, simulate_problem
from tests.calibration.test_petab_problems import closed_form_b, thin_problem


def netdsl(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "netdsl", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def test_simulate_problem_writes_the_table_and_petabs_chi2_llh(tmp_path):
    problem = thin_problem(tmp_path / "p")
    result = simulate_problem(problem, tmp_path / "out")
    table = pd.read_csv(tmp_path / "out" / "simulations.tsv", sep="\t")
    assert list(table.columns) == ["observableId", "simulationConditionId", "time",
                                   "simulation"]
    np.testing.assert_allclose(table["simulation"],
                               closed_form_b(np.array([0.5, 1.0, 4.0]), 0.5, 0.2), rtol=1e-7)
    written = yaml.safe_load((tmp_path / "out" / "result.yaml").read_text())
    assert written == result
    pp = petab.Problem.from_yaml(str(problem))
    assert result["llh"] == pytest.approx(
        petab.calculate_llh(pp.measurement_df, table, pp.observable_df, pp.parameter_df),
        rel=1e-12)
    objective = load_objective(problem)
    llh, chi2 = objective.llh_chi2(objective.estimated.nominal)
    assert llh == pytest.approx(result["llh"], rel=1e-10)
    assert chi2 == pytest.approx(result["chi2"], rel=1e-10)


def test_cli_simulate_problem(tmp_path):
    problem = thin_problem(tmp_path / "p")
    done = netdsl("simulate", problem, "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    assert "warning" not in done.stderr
    assert done.stderr.startswith("chi2 ")
    assert (tmp_path / "out" / "simulations.tsv").exists()


@pytest.mark.parametrize("extra, message", [
    (("--t-end", "3"), "--t-end: not options of simulate PROBLEM.yaml"),
    (("--set", "k1=2"), "--set: not options of simulate PROBLEM.yaml"),
    (("--plot",), "--plot: not options of simulate PROBLEM.yaml"),
    ((), "needs --out DIR"),
])
def test_cli_simulate_problem_refuses_other_options(tmp_path, extra, message):
    problem = thin_problem(tmp_path / "p")
    out = ("--out", tmp_path / "out") if extra else ()
    done = netdsl("simulate", problem, *out, *extra)
    assert done.returncode == 2
    assert message in done.stderr
    assert "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
