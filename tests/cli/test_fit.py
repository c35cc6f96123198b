"""`netdsl fit PROBLEM`: options and their errors (one line, exit status 2)."""

import pytest

from netdsl.cli import main


@pytest.mark.parametrize("argv, message", [
    (["model.net", "--out", "f"], "model.net: not a calibration problem (hint: give a PEtab "
     "problem .yaml/.yml or a scene calibration .toml"),
    (["p.yaml", "--out", "f", "--starts", "0"], "--starts 0: must be an integer >= 1"),
    (["p.yaml", "--out", "f", "--seed", "-2"], "--seed -2: must be an integer in 0 .. 2**32"),
    (["p.yaml", "--out", "f", "--workers", "0"], "--workers 0: must be >= 1"),
    (["p.yaml", "--out", "f", "--optimizer", "bfgs"], "argument --optimizer: invalid choice: "
     "'bfgs' (choose from 'fides', 'lbfgsb')"),
    (["p.yaml", "--out", "f", "--starts", "many"], "argument --starts: invalid int value"),
    (["p.yaml"], "the following arguments are required: --out"),
    (["p.yaml", "--out", "f", "--workers", "2", "--scheduler", "tcp://h:1"],
     "argument --scheduler: not allowed with argument --workers"),
    (["p.yaml", "--out", "f", "--begin", "3"], "netdsl fit has no option --begin"),
    (["p.yaml", "--out", "f", "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "0.5"],
     "--scheduler tcp://127.0.0.1:9: no Dask scheduler answered within 0.5 s"),
])
def test_bad_options_exit_2_with_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert status(["fit", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "f").exists()


def test_an_output_folder_holding_the_problem_is_refused_before_any_work(tmp_path, capsys):
    problem = conversion_problem(tmp_path)
    capsys.readouterr()
    assert main(["fit", str(problem), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{tmp_path / 'parameters.tsv'}: error: refusing to replace: it is "
                          "not a file of an earlier fit\n  hint: choose another --out")
    assert "compiling" not in err and "fit of" not in err
    (tmp_path / "file").write_text("")
    assert main(["fit", str(problem), "--out", str(tmp_path / "file")]) == 2
    assert "file: error: cannot write: exists and is not a folder" in capsys.readouterr().err


def test_an_earlier_fit_is_refused_without_overwrite_and_an_unfinished_one_never(tmp_path,
                                                                                 capsys):
    from netdsl.calibration.report import HEADERS

    problem = conversion_problem(tmp_path)
    out = tmp_path / "fit"
    out.mkdir()
    (out / "parameters.tsv").write_text(HEADERS["parameters.tsv"] + "\n")
    (out / "result.yaml").write_text("optimizer: fides\ninterval_method: fisher\n")
    capsys.readouterr()
    assert main(["fit", str(problem), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "0.2"]) == 2
    assert capsys.readouterr().err == (
        f"{out}: error: refusing to replace: it holds the results of an earlier fit "
        "(parameters.tsv, result.yaml)\n  hint: pass --overwrite to replace them, or choose "
        "another --out\n")
    (out / "result.yaml").unlink()          # an unfinished fit: the next step is reached
    assert main(["fit", str(problem), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "0.2"]) == 2
    assert "no Dask scheduler answered" in capsys.readouterr().err


def status(argv: list[str]) -> int:
    """The exit status of netdsl argv (argparse's usage errors exit by SystemExit)."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


# ----------------------------------------------------------------------------- end to end

CONVERSION = """species A [init = 1], B
param k1 = 0.8
param k2 = 0.4
A <-> B @ k1, k2
"""
TRUTH = {"k1": 0.8, "k2": 0.4}


def conversion_problem(folder, sigma=0.02, seed=0):
    """The conversion reaction A <-> B as a PEtab problem: A measured at t = 0..10 in one
    condition, simulated at TRUTH (closed form) with normal noise sigma; k1, k2 on log10."""
    import numpy as np

    (folder / "conversion.net").write_text(CONVERSION)
    assert main(["export", str(folder / "conversion.net"), "--to", "sbml", "-o",
                 str(folder / "conversion.xml")]) == 0
    t = np.arange(11.0)
    m = closed_form(t, TRUTH["k1"], TRUTH["k2"]) + sigma * np.random.default_rng(seed).standard_normal(len(t))
    tables = {
        "measurements.tsv": ["observableId\tsimulationConditionId\ttime\tmeasurement",
                             *(f"obs_a\tc0\t{ti}\t{float(mi)!r}" for ti, mi in zip(t, m))],
        "conditions.tsv": ["conditionId", "c0"],
        "observables.tsv": ["observableId\tobservableFormula\tnoiseFormula\t"
                            "observableTransformation\tnoiseDistribution",
                            f"obs_a\tA\t{sigma}\tlin\tnormal"],
        "parameters.tsv": ["parameterId\tparameterScale\tlowerBound\tupperBound\t"
                           "nominalValue\testimate",
                           *(f"{k}\tlog10\t0.001\t1000\t1\t1" for k in TRUTH)],
    }
    for name, lines in tables.items():
        (folder / name).write_text("\n".join(lines) + "\n")
    (folder / "problem.yaml").write_text(
        "format_version: 1\nparameter_file: parameters.tsv\nproblems:\n"
        "  - sbml_files: [conversion.xml]\n    condition_files: [conditions.tsv]\n"
        "    measurement_files: [measurements.tsv]\n    observable_files: [observables.tsv]\n")
    return folder / "problem.yaml"


def closed_form(t, k1, k2):
    import numpy as np

    return (k2 + k1 * np.exp(-(k1 + k2) * t)) / (k1 + k2)


def least_squares_fit(folder, sigma=0.02):
    """scipy's least squares on the closed form, for the measurements in folder."""
    import numpy as np
    from scipy.optimize import least_squares

    rows = [r.split("\t") for r in (folder / "measurements.tsv").read_text().splitlines()[1:]]
    t, m = (np.array([float(r[i]) for r in rows]) for i in (2, 3))
    return least_squares(lambda k: (closed_form(t, *k) - m) / sigma, [1.0, 1.0],
                         xtol=1e-14, ftol=1e-14, gtol=1e-14)


@pytest.mark.slow
def test_fit_a_petab_problem_end_to_end(tmp_path, capsys):
    import numpy as np
    import yaml

    problem = conversion_problem(tmp_path)
    out = tmp_path / "fit"
    assert main(["fit", str(problem), "--out", str(out), "--starts", "4", "--workers", "2",
                 "--profile"]) == 0
    captured = capsys.readouterr()
    assert "best of 4 starts (0 failed)" in captured.out
    assert captured.err.count("  start ") == 4
    result = yaml.safe_load((out / "result.yaml").read_text())
    assert result["interval_method"] == "profile" and result["starts"]["failed"] == 0
    for name, true in TRUTH.items():
        p = result["parameters"][name]
        assert p["lower"] < true < p["upper"] and p["scale"] == "log10"
        assert p["value"] == 10 ** p["estimate"]
    # the least-squares optimum of the closed form A(t), found independently
    best = least_squares_fit(tmp_path)
    assert result["chi2"] == pytest.approx(best.cost * 2, rel=1e-6)
    for name, value in zip(TRUTH, best.x):
        assert result["parameters"][name]["value"] == pytest.approx(value, rel=1e-4)
    assert result["fval"] == pytest.approx(-result["llh"], rel=1e-7)   # no priors
    assert sorted(p.name for p in out.iterdir()) == [
        "fit_obs_a.png", "parameters.tsv", "profiles.png", "result.yaml", "starts.tsv",
        "waterfall.png"]
    fvals = [float(r.split("\t")[1]) for r in (out / "starts.tsv").read_text().splitlines()[1:]]
    assert np.all(np.diff(fvals) >= 0) and fvals[0] == result["fval"]
