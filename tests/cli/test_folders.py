"""One convention for every command that writes a folder (issue 29.5, 29.6, 29.8): --out
(default: the scene's output + _COMMAND), --overwrite, --reuse/--resume, --plot; a folder of
another command is refused; bad --grid values are errors of --grid before any run; progress
with done/total and an estimate of the time left; `netdsl --version`."""

import io
import json
import re
import shutil
import time
from pathlib import Path

import pytest

import netdsl
from netdsl.cli import main
from netdsl.cli.main import parser
from netdsl.errors import NetdslError
from netdsl.executor import TaskProgress
from netdsl.output.variants import earlier_variants, write_variant
from netdsl.output.writers import claim_folder
from netdsl.sweep import default_out

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
CHEM = """model = "models/graft.net"
[mesh]
builtin = "graft"
resolution = "coarse"
[time]
end = 0.2
dt = 0.05
output_every = 0.1
"""


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    shutil.copytree(MODELS, tmp_path / "models")
    (tmp_path / "chem.toml").write_text(CHEM)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def run(argv, capsys):
    status = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return status, err


def test_version(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"netdsl {netdsl.__version__}"


def _options(command):
    sub = next(a for a in parser()._actions if a.dest == "command").choices[command]
    return {s for a in sub._actions for s in a.option_strings}


@pytest.mark.parametrize("command, keep", [("simulate", "--resume"), ("sweep", "--reuse"),
                                           ("study", "--reuse"), ("sensitivity", None)])
def test_every_folder_command_has_the_same_options(command, keep):
    options = _options(command)
    assert {"--out", "--overwrite", "--plot"} <= options
    assert keep is None or keep in options
    assert "--no-plot" not in options


def test_study_names_its_time_steps_and_simulate_its_output_interval():
    assert "--time-steps" in _options("study") and "--dt" not in _options("study")
    assert "--dt" in _options("simulate")


def test_the_default_folder_is_the_scenes_output_plus_the_command():
    scene = MODELS / "graft_case1.toml"          # output = "../runs/graft_case1"
    for command in ("sweep", "study", "sensitivity"):
        assert default_out(scene, {}, command) == MODELS / f"../runs/graft_case1_{command}"


def test_a_folder_of_another_command_is_refused_even_with_overwrite(scratch, capsys):
    assert run(["simulate", "chem.toml", "--out", "r"], capsys)[0] == 0
    before = {p.name: p.stat().st_mtime_ns for p in (scratch / "r").iterdir()}
    start = time.perf_counter()
    for extra in ([], ["--overwrite"]):
        status, err = run(["sweep", "chem.toml", "--grid", "kdC=0.5,1", "--out", "r", *extra],
                          capsys)
        assert status == 2 and len(err.strip().splitlines()) == 2, err
        assert "r: error: not an output folder for netdsl sweep: it holds the results of " \
               "netdsl simulate (run.json)" in err and "choose another --out" in err
        assert "Dask" not in err
    assert time.perf_counter() - start < 10
    assert {p.name: p.stat().st_mtime_ns for p in (scratch / "r").iterdir()} == before
    (scratch / "s").mkdir()
    (scratch / "s" / "sweep.csv").write_text("kdC,status\n")
    status, err = run(["simulate", "chem.toml", "--out", "s"], capsys)
    assert status == 2 and "holds the results of netdsl sweep (sweep.csv)" in err


def _earlier_sweep(folder, status):
    folder.mkdir()
    (folder / "sweep.csv").write_text("kdC,status\n")
    (folder / "sweep.png").write_bytes(b"png")
    variant = folder / "kdC=1"
    variant.mkdir()
    (variant / "summary.csv").write_text("t\n0\n")
    write_variant(variant, {"settings": {"kdC": "1"}}, {"status": status, "error": "why"})
    (folder / ".kdC=2.partial").mkdir()
    (folder / "notes.txt").write_text("mine")


def test_an_earlier_sweep_is_kept_refused_or_replaced(tmp_path):
    out = tmp_path / "s"
    _earlier_sweep(out, "ok")
    earlier, blocks = earlier_variants(out, ("sweep.csv", "sweep.png"))
    assert sorted(p.name for p in earlier) == [".kdC=2.partial", "kdC=1", "sweep.csv",
                                               "sweep.png"] and blocks
    with pytest.raises(NetdslError, match=r"refusing to replace: it holds the results of an "
                       r"earlier sweep .*\n  hint: pass --reuse to keep its finished "
                       r"variants, --overwrite to replace them, or choose another --out"):
        claim_folder(out, "sweep", earlier, blocks=blocks, overwrite=False,
                     keep_hint="--reuse to keep its finished variants")
    claim_folder(out, "sweep", earlier, blocks=blocks, overwrite=False, keeping=True)
    assert (out / "kdC=1" / "variant.json").exists()                   # --reuse keeps it
    claim_folder(out, "sweep", earlier, blocks=blocks, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]      # only others' files


def test_a_sweep_whose_variants_all_failed_does_not_block(tmp_path):
    out = tmp_path / "s"
    _earlier_sweep(out, "failed")
    earlier, blocks = earlier_variants(out, ("sweep.csv", "sweep.png"))
    assert not blocks
    claim_folder(out, "sweep", earlier, blocks=blocks, overwrite=False)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("grid, message", [
    ("Dm=0,abc", "--grid Dm=abc: error: expected number, got str 'abc'"),
    ("time.dt=0.1,-1", "--grid time.dt=-1: error: must be > 0, got -1"),
    ("growth.gain=1,yes", "--grid growth.gain=yes: error:"),
])
def test_a_bad_grid_value_is_an_error_of_grid_before_any_run(tmp_path, capsys, grid,
                                                              message):
    start = time.perf_counter()
    status, err = run(["sweep", MODELS / "aneurysm_case1.toml", "--grid", grid, "--out",
                       tmp_path / "s"], capsys)
    assert status == 2 and err.strip().splitlines() == [err.strip()] and message in err, err
    assert "aneurysm_case1.toml" not in err and "Dask" not in err
    assert time.perf_counter() - start < 10 and not (tmp_path / "s").exists()


def test_progress_shows_done_total_failures_and_time_left():
    log = io.StringIO()
    progress = TaskProgress(3, "variants", log)
    progress.start -= 6.0                      # as if the first task took 6 s
    progress.finished("a: ok, 6.0 s, 100 MB")
    progress.finished("b: failed: diverged", ok=False)
    progress.finished("c: ok, 6.1 s, 100 MB")
    lines = log.getvalue().splitlines()
    assert lines[0] == "  a: ok, 6.0 s, 100 MB"
    assert re.fullmatch(r"\[#{10}\.{20}\] 1/3 variants, 6 s, about 12 s left", lines[1])
    assert re.fullmatch(r"\[#{20}\.{10}\] 2/3 variants \(1 failed\), 6 s, about 3 s left",
                        lines[3])
    assert re.fullmatch(r"\[#{30}\] 3/3 variants \(1 failed\), 6 s", lines[5])


def test_sobol_samples_not_a_power_of_two_warn_and_a_rerun_needs_overwrite(tmp_path, capsys):
    argv = ["sensitivity", MODELS / "aneurysm.net", "--observe", "MMP", "--at-equilibrium",
            "--vary", "TGFb=0.3:0.7", "--samples", "100", "--out", tmp_path / "sa"]
    status, err = run(argv, capsys)
    assert status == 0 and "warning: --samples 100: Sobol' sampling is balanced only for a " \
                           "power of 2; use --samples 64 or 128" in err
    assert sorted(p.name for p in (tmp_path / "sa").iterdir()) == ["indices.csv",
                                                                   "samples.csv"]
    status, err = run(argv, capsys)
    assert status == 2 and "earlier sensitivity (indices.csv, samples.csv)" in err
    assert run(argv + ["--overwrite", "--plot", "--samples", "64"], capsys)[0] == 0
    assert (tmp_path / "sa" / "indices.png").read_bytes()[:4] == b"\x89PNG"
    status, err = run(argv[:-2], capsys)
    assert status == 2 and "needs --out DIR" in err


def test_a_failed_simulates_folder_is_rerun_into_without_overwrite(scratch, capsys):
    (scratch / "r").mkdir()
    (scratch / "r" / "run.json").write_text(json.dumps({"status": "failed"}))
    (scratch / "r" / "FAILED").write_text("diverged\n")
    assert run(["simulate", "chem.toml", "--out", "r"], capsys)[0] == 0
    assert not (scratch / "r" / "FAILED").exists()


@pytest.mark.parametrize("command, keep, extra", [
    ("simulate", "--resume", []), ("sweep", "--reuse", ["--grid", "kdC=1,2"]),
    ("study", "--reuse", [])])
def test_keeping_and_overwriting_exclude_each_other(scratch, capsys, command, keep, extra):
    status, err = run([command, "chem.toml", *extra, keep, "--overwrite", "--out", "o"],
                      capsys)
    assert status == 2 and f"{keep} and --overwrite exclude each other" in err, err
    assert not (scratch / "o").exists()


def test_a_bad_value_of_a_two_key_grid_is_blamed_on_its_key(tmp_path, capsys):
    status, err = run(["sweep", MODELS / "aneurysm_case1.toml", "--grid", "time.dt=0.1,0.05",
                       "--grid", "Dm=0,abc", "--out", tmp_path / "s"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("--grid Dm=abc: error: expected number, got str 'abc'"), err
    assert not (tmp_path / "s").exists()
