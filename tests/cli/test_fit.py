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
])
def test_bad_options_exit_2_with_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert status(["fit", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "f").exists()


def status(argv: list[str]) -> int:
    """The exit status of netdsl argv (argparse's usage errors exit by SystemExit)."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code
