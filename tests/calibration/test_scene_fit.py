"""A scene calibration recovers known parameters: synthetic data of the coarse aneurysm case 1
(2 years, the volume and the wall thickness at Z = 0 every half year, 1 % Gaussian noise with a
fixed seed), the decay rate kd and the growth gain started away from the truth and fitted
through ``netdsl.calibration.optimize.fit``; the truth lies inside the 95 % intervals."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from netdsl.calibration.optimize import fit
from netdsl.calibration.scene import load_objective

ROOT = Path(__file__).resolve().parents[2]
TRUTH = {"kd": 1.0, "growth.gain": 6.5}
TIMES = (0.5, 1.0, 1.5, 2.0)
SIGMA = {"volume": 0.005, "wall": 0.002}      # mm^3 and mm: about 1 % of the values

CALIBRATION = '''scene = "aneurysm_case1.toml"
measurements = "data.tsv"

[settings]
mesh.resolution = "coarse"
time.end = 2.0
time.output_every = 0.5

[parameters.kd]
scale = "log10"
lower = 0.3
upper = 3.0
nominal = {kd}

[parameters."growth.gain"]
scale = "log10"
lower = 1.0
upper = 30.0
nominal = {gain}

[observables.wall]
measure = "thickness"
z = 0.0
'''


def write_table(path: Path, values) -> None:
    rows = ["observableId\ttime\tmeasurement\tnoiseParameters"]
    keys = [(obs, t) for obs in SIGMA for t in TIMES]
    rows += [f"{obs}\t{t}\t{float(v)!r}\t{SIGMA[obs]}" for (obs, t), v in zip(keys, values)]
    path.write_text("\n".join(rows) + "\n")


@pytest.mark.slow
def test_fit_recovers_known_parameters_within_intervals(tmp_path):
    for name in ("aneurysm.net", "aneurysm_case1.toml"):
        shutil.copy(ROOT / "models" / name, tmp_path / name)
    n = len(SIGMA) * len(TIMES)
    write_table(tmp_path / "data.tsv", np.ones(n))
    (tmp_path / "truth.toml").write_text(CALIBRATION.format(kd=TRUTH["kd"],
                                                            gain=TRUTH["growth.gain"]))
    (tmp_path / "fit.toml").write_text(CALIBRATION.format(kd=0.6, gain=10.0))
    with load_objective(tmp_path / "truth.toml", workers=2) as truth:
        clean = truth.simulate([truth.estimated.nominal])[0]
    sigma = np.repeat(list(SIGMA.values()), len(TIMES))
    write_table(tmp_path / "data.tsv",
                clean + sigma * np.random.default_rng(33).standard_normal(n))

    with load_objective(tmp_path / "fit.toml", workers=2) as objective:
        result = fit(objective, starts=1, seed=0, out=tmp_path / "out", progress=False)
        runs = objective.runs
    assert result.names == ("kd", "growth.gain") and result.interval_method == "fisher"
    for name, value in zip(result.names, result.linear):
        low, high = result.intervals[name]
        assert low < TRUTH[name] < high, (name, low, high)
        assert low < value < high and (high - low) / value < 0.5
        assert value == pytest.approx(TRUTH[name], rel=0.1)
    assert result.chi2 < 2 * n
    assert runs <= 3 * result.fevals + 3          # forward differences: n + 1 runs a gradient
    written = yaml.safe_load((tmp_path / "out" / "result.yaml").read_text())
    assert written["parameters"]["kd"]["value"] == pytest.approx(result.linear[0], rel=1e-12)
    assert (tmp_path / "out" / "fit_wall.png").stat().st_size > 0
