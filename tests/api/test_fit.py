"""netdsl.fit from Python: an Objective or a problem file, plain data back."""

import numpy as np
import pytest

import netdsl
from netdsl.calibration.optimize import FitResult
from tests.calibration.test_optimize import analytic, straight_line


def test_fit_an_objective_from_the_package(tmp_path):
    objective = straight_line()
    fitted = netdsl.fit(objective, starts=2, workers=1, out=tmp_path / "fit")
    assert isinstance(fitted, netdsl.FitResult) and netdsl.FitResult is FitResult
    np.testing.assert_allclose(fitted.linear, analytic(objective)[0], rtol=1e-7)
    assert fitted.names == ("a", "b") and set(fitted.intervals) == {"a", "b"}
    assert (tmp_path / "fit" / "result.yaml").is_file()
    assert {"fit", "FitResult", "load_objective"} <= set(dir(netdsl))


@pytest.mark.parametrize("path", ["model.net", "problem.json", "scene"])
def test_a_file_that_is_no_calibration_problem_is_refused(path):
    with pytest.raises(netdsl.NetdslError, match=rf"{path}: not a calibration problem: give a "
                       r"PEtab problem \(\.yaml or \.yml\) or a scene calibration \(\.toml\)"):
        netdsl.fit(path)
