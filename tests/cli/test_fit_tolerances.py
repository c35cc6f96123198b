"""netdsl fit --rtol/--atol: the integrators' tolerances of a PEtab problem, refused where
they do not apply."""

from __future__ import annotations

import pytest

import netdsl
from netdsl.cli.main import main
from tests.calibration.test_petab_problems import thin_problem


def test_tolerances_reach_the_petab_objective(tmp_path):
    with netdsl.load_objective(thin_problem(tmp_path), rtol=1e-11, atol=1e-13) as objective:
        assert (objective.rtol, objective.atol) == (1e-11, 1e-13)


@pytest.mark.parametrize("argv, message", [
    (["--rtol", "0"], "--rtol 0.0: must be a number between 0 and 1"),
    (["--atol", "2"], "--atol 2.0: must be a number between 0 and 1"),
])
def test_bad_tolerances_exit_2_with_one_line(tmp_path, capsys, argv, message):
    problem = thin_problem(tmp_path)
    assert main(["fit", str(problem), "--out", str(tmp_path / "fit"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(message) and len(err.splitlines()) == 1


def test_tolerances_are_refused_for_a_scene_calibration_and_an_objective(tmp_path):
    with pytest.raises(netdsl.NetdslError, match="--rtol applies to PEtab problems"):
        netdsl.load_objective(tmp_path / "cal.toml", rtol=1e-9)
    with netdsl.load_objective(thin_problem(tmp_path)) as objective:
        with pytest.raises(netdsl.NetdslError, match="rtol and atol apply to a problem file"):
            netdsl.fit(objective, atol=1e-12)
