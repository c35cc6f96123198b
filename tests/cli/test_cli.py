"""The `netdsl` commands end to end on the paper's models."""

import csv

import numpy as np
import pytest

from netdsl.cli import main
from netdsl.network.functions import hill_value


def read_csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_compile_prints_equations_sparsity_and_coupling(capsys, tmp_path):
    emitted = tmp_path / "kernels.py"
    assert main(["compile", "models/aneurysm.net", "--set", "a_amp=1", "--emit", "py",
                 str(emitted)]) == 0
    out = capsys.readouterr().out
    assert "coupling: two-way (reads tr_sigma)" in out
    assert "dMMP/dt" in out and "Jacobian sparsity" in out
    assert "def rates" in emitted.read_text()
    assert main(["compile", "models/graft.net", "--latex"]) == 0
    out = capsys.readouterr().out
    assert "coupling: one-way" in out and "\\frac" in out


def test_simulate_well_mixed_writes_species_columns(tmp_path):
    out = tmp_path / "run.csv"
    assert main(["simulate", "models/aneurysm.net", "--t-end", "8", "--dt", "0.5",
                 "--set", "TGFb=0.5", "--out", str(out), "--plot", str(tmp_path / "r.png")]) == 0
    data = read_csv(out)
    assert list(data) == ["t", "MAPK", "Smad", "MMP", "TIMP"]
    f = lambda c: hill_value(c, 1.2, 0.5)  # noqa: E731
    # MAPK' = f(0.5) - MAPK from 0: MAPK = 0.5 (1 - e^-t)
    assert np.allclose(data["MAPK"], f(0.5) * (1 - np.exp(-data["t"])), atol=1e-6)
    assert (tmp_path / "r.png").stat().st_size > 1000


def test_equilibrium_reproduces_the_mmp_curve(tmp_path, capsys):
    out = tmp_path / "eq.csv"
    assert main(["equilibrium", "models/aneurysm.net", "--input", "TGFb=0:1:101",
                 "--observe", "MMP", "--out", str(out), "--plot", str(tmp_path / "eq.png")]) == 0
    data = read_csv(out)
    f = np.vectorize(lambda c: hill_value(c, 1.2, 0.5))
    T = data["TGFb"]
    assert np.allclose(data["MMP"], f(f(T)) * (1 - f(f(f(T)))), atol=1e-8)
    assert "dMMP/dTGFb" in data and data["stable"].all()
    assert "MMP: max 0.2502" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["simulate", "models/graft.net", "--t-end", "1", "--dt", "0.1", "--set", "nope=1"],
     "--set nope"),
    (["simulate", "models/graft.net", "--t-end", "1"], "needs --t-end and --dt"),
    (["equilibrium", "models/aneurysm.net", "--input", "TGFb=0:1"], "START:STOP:COUNT"),
    (["equilibrium", "models/aneurysm.net", "--input", "TGFb=0:1:5", "--observe", "Q"],
     "--observe Q"),
    (["compile", "models/missing.net"], "cannot read model file"),
])
def test_bad_invocations_exit_2_with_a_message(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("command", ["study", "sweep", "sensitivity"])
def test_jobs_is_not_an_option_any_more(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "models/graft_case1.toml", "--jobs", "2", "--out", "x",
              *(["--observe", "theta_max"] if command == "sensitivity" else [])])
    assert exit_.value.code == 2
    assert "unrecognized arguments: --jobs 2" in capsys.readouterr().err


@pytest.mark.parametrize("argv, line", [
    (["sweep", "models/graft_case1.toml", "--no-plot"],
     "netdsl sweep: error: unrecognized arguments: --no-plot; did you mean --plot for "
     "--no-plot? (see netdsl sweep --help)"),
    (["study", "models/graft_case1.toml", "--dt", "0.1"],
     "netdsl study: error: unrecognized arguments: --dt 0.1; netdsl study has no option --dt "
     "(see netdsl study --help)"),
    (["simulate"], "netdsl simulate: error: the following arguments are required: model "
     "(see netdsl simulate --help)"),
    (["bogus"], "netdsl: error: argument command: invalid choice: 'bogus'"),
])
def test_a_usage_mistake_is_one_line_with_exit_2(argv, line, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(line), err
