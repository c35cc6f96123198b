"""Scene calibration files: every key checked on load (one line naming the file and key, with
a hint), and the objective of a coarse aneurysm run: its finite-difference gradient against
differences of its own values at a finer central step, the runs per gradient, the cache, the
Fisher information, llh and chi2 against PEtab's formula, and the tube measures against the
run's own outputs."""

import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from petab.v1.calculate import calculate_single_llh

from netdsl.calibration.scene import load_objective
from netdsl.errors import NetdslError

ROOT = Path(__file__).resolve().parents[2]
NETDSL = Path(sys.executable).parent / "netdsl"

HEAD = '''scene = "aneurysm_case1.toml"
{measurements}
[settings]
mesh.resolution = "coarse"
time.end = 1.0
time.output_every = 0.5

[parameters.kd]
scale = "log10"
lower = 0.3
upper = 3.0
nominal = 1.2

[parameters."growth.gain"]
scale = "log10"
lower = 1.0
upper = 30.0
nominal = 5.0

[observables.wall]
measure = "thickness"
z = 0.0

[observables.r0]
measure = "inner_radius"
z = 0.0
'''
TABLE = """observableId\ttime\tmeasurement\tnoiseParameters\tobservableTransformation
volume\t0.5\t0.45\t0.005\tlin
volume\t1.0\t0.50\t0.005\tlog
wall\t1.0\t0.20\t0.002\tlin
r0\t1.0\t0.55\t0.003\tlin
inner_radius_z0\t1.0\t0.57\t0.003\tlog10
"""


def folder(tmp_path: Path, text: str = HEAD.format(measurements='measurements = "m.tsv"'),
           table: str = TABLE) -> Path:
    for name in ("aneurysm.net", "aneurysm_case1.toml"):
        shutil.copy(ROOT / "models" / name, tmp_path / name)
    (tmp_path / "m.tsv").write_text(table)
    (tmp_path / "cal.toml").write_text(text)
    return tmp_path / "cal.toml"


def error_of(path: Path) -> str:
    with pytest.raises(NetdslError) as err:
        load_objective(path)
    text = str(err.value)
    assert "\n" not in text
    return text


@pytest.mark.parametrize("old, new, expected", [
    ('scene = "aneurysm_case1.toml"', 'scene = "aneurysm_case1.toml"\nmeasurment = 1',
     "[measurment]: error: unknown key; did you mean measurements?"),
    ("[parameters.kd]", "[parameters.kdd]",
     "cal.toml: [parameters.kdd]: error: aneurysm.net has no parameter 'kdd'; did you mean kd?"),
    ('[parameters."growth.gain"]', '[parameters."growth.gian"]',
     "cal.toml: [parameters.growth.gian]: error: unknown key; did you mean growth.gain?"),
    ("lower = 0.3", "lowr = 0.3",
     "[parameters.kd.lowr]: error: unknown key; did you mean parameters.kd.lower?"),
    ('scale = "log10"\nlower = 0.3', 'scale = "log2"\nlower = 0.3',
     "[parameters.kd.scale]: error: 'log2' is not one of lin, log, log10; did you mean log?"),
    ("nominal = 1.2", "nominal = 4.0",
     "[parameters.kd.nominal]: error: nominal 4 lies outside [0.3, 3]"),
    ('scale = "log10"\nlower = 0.3', 'scale = "lin"\nlower = -1.0',
     "the model refuses this value: negative rate constant (kd = -1)"),
    ("upper = 30.0", "upper = 0.5",
     "[parameters.growth.gain]: error: lower (1) must be below upper (0.5)"),
    ("time.end = 1.0", "time.end = 1.0\ngrowth.gain = 2",
     "[settings.growth.gain]: error: growth.gain is estimated ([parameters.growth.gain]) "
     "and fixed here"),
    ('measure = "thickness"', 'measure = "thicknes"',
     "[observables.wall.measure]: error: 'thicknes' is not one of thickness, inner_radius; "
     "did you mean thickness?"),
    ("z = 0.0\n\n[observables.r0]", "z = 7.0\n\n[observables.r0]",
     "[observables.wall.z]: error: z = 7 lies outside the tube (Z from 0 to 3 mm)"),
    ("[settings]", 'data = 3\n[settings]',
     "[data]: error: expected a table: write [data] and its keys below it"),
    ("time.end = 1.0", 'time.end = 1.0\noutput.fields = ["theta"]',
     "[observables.wall]: error: tube measures read the displacement: add \"u\" to "
     "output.fields"),
    ('scene = "aneurysm_case1.toml"', 'scene = "aneurysm_case9.toml"',
     "[scene]: error: no such scene file"),
])
def test_calibration_keys_are_checked(tmp_path, old, new, expected):
    text = HEAD.format(measurements='measurements = "m.tsv"')
    assert old in text
    message = error_of(folder(tmp_path, text.replace(old, new, 1)))
    assert str(tmp_path / "cal.toml") in message
    assert expected in message


@pytest.mark.parametrize("old, new, expected", [
    ("volume\t0.5", "volum\t0.5", "m.tsv:2: error: unknown observable 'volum'; did you mean "
     "volume? (a summary.csv column or an [observables] name)"),
    ("volume\t0.5", "volume\t0.7", "m.tsv:2: error: time 0.7 is not an output time of the "
     "scene (time.output_every = 0.5, time.end = 1)"),
    ("0.50\t0.005\tlog", "-0.5\t0.005\tlog",
     "m.tsv:3: error: measurement -0.5 must be > 0 under the log transformation"),
    ("0.20\t0.002", "0.20\t0", "m.tsv:4: error: noiseParameters (sigma) must be > 0"),
    ("0.20\t0.002\tlin", "0.20\t0.002\tlni", "m.tsv:4: error: observableTransformation "
     "'lni' is not one of lin, log, log10; did you mean lin?"),
    ("\tnoiseParameters", "\tnoiseParameter", "m.tsv: error: unknown column "
     "'noiseParameter'; did you mean noiseParameters?"),
    ("0.45", "abc", "m.tsv:2: error: measurement 'abc' is not a number"),
])
def test_measurement_table_is_checked(tmp_path, old, new, expected):
    assert old in TABLE
    assert expected in error_of(folder(tmp_path, table=TABLE.replace(old, new, 1)))


def test_measurements_given_once_and_inline_rows_located(tmp_path):
    both = HEAD.format(measurements='measurements = "m.tsv"') + \
        '[data.volume]\ntime = [0.5]\nmeasurement = [0.4]\nsigma = 0.01\n'
    assert "[measurements]: error: give the measurements once" in error_of(
        folder(tmp_path, both))
    inline = HEAD.format(measurements="") + \
        '[data.volume]\ntime = [0.5, 0.75]\nmeasurement = [0.4, 0.5]\nsigma = 0.01\n'
    assert ("cal.toml: [data.volume] entry 2: error: time 0.75 is not an output time"
            in error_of(folder(tmp_path, inline)))


def test_tube_measures_need_the_tube(tmp_path):
    for name in ("graft.net", "graft_case1.toml"):
        shutil.copy(ROOT / "models" / name, tmp_path / name)
    text = (HEAD.format(measurements='measurements = "m.tsv"')
            .replace("aneurysm_case1.toml", "graft_case1.toml")
            .replace("[parameters.kd]\nscale = \"log10\"\nlower = 0.3\nupper = 3.0\n"
                     "nominal = 1.2\n", ""))
    message = error_of(folder(tmp_path, text))
    assert "[observables.wall]: error: tube measures need the built-in tube mesh" in message


def test_cli_reports_one_line_and_exit_2(tmp_path):
    path = folder(tmp_path, HEAD.format(measurements='measurements = "m.tsv"')
                  .replace("[parameters.kd]", "[parameters.kdd]"))
    done = subprocess.run([str(NETDSL), "fit", str(path), "--out", str(tmp_path / "fit")],
                          capture_output=True, text=True)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "[parameters.kdd]" in lines[0] and "did you mean kd?" in lines[0]
    assert not (tmp_path / "fit").exists()


@pytest.fixture(scope="module")
def objective(tmp_path_factory):
    path = folder(tmp_path_factory.mktemp("scene"))
    with load_objective(path, workers=2) as obj:
        yield obj


def test_gradient_against_finer_central_differences(objective):
    x = objective.estimated.nominal
    before = objective.runs
    f, g = objective.value_and_gradient(x)
    assert objective.runs - before == 3                    # forward: n + 1 runs
    assert objective.value_and_gradient(x)[0] == f and objective.runs - before == 3
    h = 1e-4                                               # central, on the log10 scale
    points = [x + s * h * e for e in np.eye(2) for s in (1, -1)]
    values = [objective(p) for p in points]
    reference = np.array([(values[0] - values[1]) / (2 * h), (values[2] - values[3]) / (2 * h)])
    np.testing.assert_allclose(g, reference, rtol=1e-4)
    assert np.all(np.abs(g) > 1.0)                         # a real slope, not round-off


def test_llh_chi2_fisher_and_simulation_table(objective):
    x = objective.estimated.nominal
    table = objective.simulation_table(x)
    assert list(table.columns[:6]) == ["observableId", "simulationConditionId", "time",
                                       "measurement", "simulation", "noiseParameters"]
    llh, chi2 = objective.llh_chi2(x)
    rows = table.itertuples()
    expected = sum(calculate_single_llh(r.measurement, r.simulation,
                                        r.observableTransformation, "normal",
                                        r.noiseParameters) for r in rows)
    assert llh == pytest.approx(expected, rel=1e-12)
    assert objective(x) == pytest.approx(-llh, rel=1e-14)
    lin = table.observableTransformation == "lin"
    r_lin = ((table.simulation - table.measurement) / table.noiseParameters)[lin]
    assert chi2 > float((r_lin ** 2).sum()) > 0
    fim = objective.fisher(x)
    assert fim.shape == (2, 2) and np.all(np.linalg.eigvalsh(fim) > 0)
    clone = pickle.loads(pickle.dumps(objective))
    assert clone.estimated.names == ("kd", "growth.gain") and clone.runs == 0


def test_tube_measures_match_the_run_outputs(objective, tmp_path):
    table = objective.simulation_table(objective.estimated.nominal)
    sim = dict(zip(table.observableId, table.simulation))
    assert sim["r0"] == pytest.approx(sim["inner_radius_z0"], rel=1e-12)
    done = subprocess.run(
        [str(NETDSL), "simulate", objective.calibration.scene, "--out", str(tmp_path / "run"),
         "--resolution", "coarse", "--set", "time.end=1.0", "--set", "time.output_every=0.5",
         "--set", "kd=1.2", "--set", "growth.gain=5.0"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    thickness = np.loadtxt(tmp_path / "run" / "thickness_vs_z.csv", delimiter=",", skiprows=1)
    assert sim["wall"] == pytest.approx(thickness[0, 1], rel=1e-12)
