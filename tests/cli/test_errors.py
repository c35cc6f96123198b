"""Every bad input ends in exit 2 and one located line, never a traceback (issue 11).

Each reproduction runs through `netdsl.cli.main` (stderr captured) or a subprocess; the
assertion is the exit status and the absence of "Traceback" in what the user sees."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from netdsl.cli import main
from netdsl.cli.main import guarded

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"


def run(argv, capsys):
    status = main([str(a) for a in argv])
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "Traceback" not in text, text
    return status, captured.err


def expect_2(argv, capsys, *fragments):
    status, err = run(argv, capsys)
    assert status == 2, err
    for fragment in fragments:
        assert fragment in err, err
    return err


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """A scratch folder with models/ copied in, as the working folder."""
    shutil.copytree(MODELS, tmp_path / "models")
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ----------------------------------------------------------------------------- model files

@pytest.mark.parametrize("text", ["", "# only a comment\n", "\n\n  \n"],
                         ids=["empty", "comment", "blank"])
@pytest.mark.parametrize("command", ["compile", "simulate"])
def test_empty_model_is_an_error_or_a_clean_compile(scratch, capsys, text, command):
    (scratch / "e.net").write_text(text)
    extra = ["--t-end", "1", "--dt", "0.5"] if command == "simulate" else []
    status, err = run([command, "e.net", *extra], capsys)
    assert status in (0, 2), err
    if status == 2:
        assert "e.net" in err


def test_non_utf8_model(scratch, capsys):
    # bytes that are not UTF-8 (0xff never is) and not XML (no leading "<")
    (scratch / "b.net").write_bytes(b"species A\n" + bytes(range(128, 256)) * 8)
    expect_2(["compile", "b.net"], capsys, "b.net:", "not UTF-8")
    (scratch / "latin1.net").write_bytes("species A\nspecies caf\xe9\n".encode("latin-1"))
    expect_2(["compile", "latin1.net"], capsys, "latin1.net:2:", "not UTF-8")


def test_control_characters_of_a_model_line_are_escaped_and_the_caret_follows(scratch, capsys):
    (scratch / "esc.net").write_text("species A\nA -> @ k\x1b[31m\n")
    err = expect_2(["compile", "esc.net"], capsys, "esc.net:2:9:", "A -> @ k\\x1b[31m")
    assert "\x1b" not in err and all(c.isprintable() for c in err.replace("\n", ""))
    source, caret = err.splitlines()[1:3]
    assert source.index("\\x1b") == caret.index("^")


def test_misspelt_keyword_names_it_and_suggests_the_keyword(scratch, capsys):
    (scratch / "k.net").write_text("specis A\n")
    expect_2(["compile", "k.net"], capsys, "k.net:1:1", "unknown keyword 'specis'",
             "did you mean 'species'")


def test_wrong_arity_gives_the_signature(scratch, capsys):
    (scratch / "h.net").write_text("species A\n-> A @ hill(2)\nA -> @ 1\n")
    expect_2(["compile", "h.net"], capsys, "h.net:2:8", "hill(c, n, EC50)")


def test_division_by_zero_in_a_parameter_points_at_the_parameter(scratch, capsys):
    (scratch / "z.net").write_text("species A\nparam k = 1/0\n-> A @ k\nA -> @ 1\n")
    expect_2(["compile", "z.net"], capsys, "z.net:2:", "parameter 'k'")


def test_non_ascii_name_states_the_rule(scratch, capsys):
    (scratch / "u.net").write_text("species TNFα\n")
    expect_2(["compile", "u.net"], capsys, "u.net:1:", "non-ASCII", "ASCII identifiers")


# ----------------------------------------------------------------------------- output paths

def test_emit_into_a_missing_folder_or_onto_a_folder(scratch, capsys):
    expect_2(["compile", "models/graft.net", "--emit", "py", "nodir/sub/x.py"], capsys,
             "nodir/sub/x.py", "no such folder")
    expect_2(["compile", "models/graft.net", "--emit", "py", "models"], capsys,
             "models", "is a folder")
    assert not list(scratch.glob(".*.tmp")) and not (scratch / "nodir").exists()


def test_well_mixed_out_uncreatable(scratch, capsys):
    argv = ["simulate", "models/graft.net", "--t-end", "1", "--dt", "0.5"]
    expect_2(argv + ["--out", "/proc/x.csv"], capsys, "/proc/x.csv")
    (scratch / "afile").write_text("")
    expect_2(argv + ["--out", "afile/x.csv"], capsys, "afile/x.csv")


SCENE = ["simulate", "models/graft_case1.toml", "--resolution", "coarse",
         "--set", "time.end=0.1", "--set", "time.dt=0.05", "--set", "time.output_every=0.1"]


def test_scene_out_is_an_existing_file(scratch, capsys):
    (scratch / "afile").write_text("keep")
    expect_2(SCENE + ["--out", "afile"], capsys, "afile", "not a folder")
    assert (scratch / "afile").read_text() == "keep"


@pytest.mark.parametrize("target", ["/proc/x", "afile/sub"])
def test_scene_out_uncreatable(scratch, capsys, target):
    (scratch / "afile").write_text("")
    expect_2(SCENE + ["--out", target], capsys, target)


@pytest.mark.skipif(os.geteuid() == 0, reason="running as root: chmod 555 does not stop root "
                    "from writing, so a read-only folder cannot be made here (the uncreatable "
                    "/proc and file-as-parent paths cover the same code)")
def test_scene_out_read_only_folder(scratch, capsys):
    folder = scratch / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        expect_2(SCENE + ["--out", folder], capsys, "ro", "cannot write")
        expect_2(["simulate", "models/graft.net", "--t-end", "1", "--dt", "0.5", "--out",
                  folder / "x.csv"], capsys, "x.csv")
    finally:
        folder.chmod(0o755)


def test_huge_well_mixed_grid_is_refused(scratch, capsys):
    expect_2(["simulate", "models/graft.net", "--t-end", "1e6", "--dt", "1e-4"], capsys,
             "output rows", "at most 1,000,000")


# ----------------------------------------------------------------------------- options

@pytest.mark.parametrize("argv, fragment", [
    (["models/graft.net", "--t-end", "1", "--dt", "5"], "larger than --t-end"),
    (["models/graft.net", "--t-end", "1", "--dt", "0.5", "--resolution", "coarse"],
     "--resolution"),
    (["models/graft.net", "--t-end", "1", "--dt", "0.5", "--backend", "skfem"], "--backend"),
    (["models/graft.net", "--t-end", "1", "--dt", "0.5", "--resume"], "--resume"),
    (["models/graft_case1.toml", "--t-end", "1"], "--set time.end"),
    (["models/graft_case1.toml", "--dt", "0.1"], "--dt"),
    (["models/graft_case1.toml", "--rtol", "1e-6"], "--rtol"),
    (["models/graft_case1.toml", "--plot", "x.png"], "takes no file name"),
    (["models/graft_case1.toml", "--backend", "ode"], "[backend]"),
])
def test_options_that_do_not_apply_are_errors(scratch, capsys, argv, fragment):
    expect_2(["simulate", *argv], capsys, fragment)


def test_well_mixed_output_ends_at_t_end(scratch, capsys):
    status, _ = run(["simulate", "models/graft.net", "--t-end", "1", "--dt", "0.3",
                     "--set", "X=0", "--set", "Y=0", "--out", "r.csv"], capsys)
    assert status == 0
    t = [float(line.split(",")[0]) for line in (scratch / "r.csv").read_text().splitlines()[1:]]
    assert t == pytest.approx([0, 0.3, 0.6, 0.9, 1.0])


def test_stdout_closed_by_the_reader_exits_quietly(tmp_path):
    proc = subprocess.run(f"{sys.executable} -m netdsl compile {MODELS / 'graft.net'} | head -1",
                          shell=True, capture_output=True, text=True, timeout=600)
    assert "Traceback" not in proc.stderr and "Broken pipe" not in proc.stderr, proc.stderr
    assert proc.stdout.startswith("model ")


# ----------------------------------------------------------------------------- internal errors

def test_internal_error_exits_3_with_a_report(tmp_path, capsys):
    def boom():
        raise ZeroDivisionError("a bug")
    status = guarded(boom, ["simulate", "x"], str(tmp_path))
    err = capsys.readouterr().err
    assert status == 3 and "Traceback" not in err
    assert "internal error: ZeroDivisionError: a bug" in err and "report" in err
    reports = list(tmp_path.glob("netdsl-error-*.txt"))
    assert len(reports) == 1 and str(reports[0]) in err
    text = reports[0].read_text()
    assert "Traceback" in text and "argv: netdsl simulate x" in text and "numpy" in text


def test_os_error_from_a_path_is_a_one_line_error(capsys):
    def unreadable():
        open("/proc/nonexistent/x")
    assert guarded(unreadable) == 2
    err = capsys.readouterr().err
    assert err.startswith("/proc/nonexistent/x: error: No such file") and "Traceback" not in err


# ----------------------------------------------------------------------------- output folders

CHEM = """model = "models/graft.net"
[mesh]
builtin = "graft"
resolution = "coarse"
[time]
end = {end}
dt = 0.05
output_every = {every}
"""


def chem_scene(folder, end=0.2, every=0.1):
    """A chemistry-only scene (no mechanics): quick, and enough to exercise the run folder."""
    path = folder / "chem.toml"
    path.write_text(CHEM.format(end=end, every=every))
    return path


def test_rerun_refuses_an_earlier_runs_folder_unless_overwrite(scratch, capsys):
    scene = chem_scene(scratch)
    assert run(["simulate", scene, "--out", "r", "--plot"], capsys)[0] == 0
    assert list((scratch / "r").glob("*.png"))
    (scratch / "r" / "notes.txt").write_text("mine")
    before = (scratch / "r" / "summary.csv").stat().st_mtime_ns
    expect_2(["simulate", scene, "--out", "r"], capsys, "earlier simulate", "--overwrite")
    assert (scratch / "r" / "summary.csv").stat().st_mtime_ns == before
    assert run(["simulate", scene, "--out", "r", "--overwrite"], capsys)[0] == 0
    assert not list((scratch / "r").glob("*.png"))          # old plots removed
    assert (scratch / "r" / "notes.txt").read_text() == "mine"  # other files kept
    assert json.loads((scratch / "r" / "run.json").read_text())["status"] == "completed"


def test_resume_without_a_checkpoint_creates_nothing(scratch, capsys):
    scene = chem_scene(scratch)
    expect_2(["simulate", scene, "--out", "fresh", "--resume"], capsys, "no checkpoint")
    assert not (scratch / "fresh").exists()


def test_sigint_stops_like_sigterm(scratch):
    scene = chem_scene(scratch, end=200.0, every=0.5)
    out = scratch / "long"
    proc = subprocess.Popen([sys.executable, "-m", "netdsl", "simulate", str(scene), "--out",
                             str(out)], stderr=subprocess.PIPE, text=True)
    start = time.time()
    while time.time() - start < 300:
        summary = out / "summary.csv"
        if summary.exists() and len(summary.read_text().splitlines()) >= 4:
            break
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130
    err = proc.stderr.read()
    assert "interrupted by SIGINT" in err and "--resume" in err and "Traceback" not in err
    report = json.loads((out / "run.json").read_text())
    assert report["status"] == "interrupted" and "--resume" in report["resume"]
    rows = (out / "summary.csv").read_text().splitlines()
    assert float(rows[-1].split(",")[0]) == report["last_output_time"]
    assert not list(out.glob(".*.tmp"))


def test_equilibrium_output_paths_checked_first(scratch, capsys):
    expect_2(["equilibrium", "models/aneurysm.net", "--input", "TGFb=0:1:5", "--out",
              "nodir/eq.csv"], capsys, "nodir/eq.csv", "no such folder")
    expect_2(["equilibrium", "models/aneurysm.net", "--input", "TGFb=0:1:5", "--plot",
              "models"], capsys, "models", "is a folder")


@pytest.mark.parametrize("w", ["-0.5", "1.5", "-a", "log(0)"])
def test_logic_weight_outside_0_1_is_rejected_with_the_line(scratch, capsys, w):
    (scratch / "w.net").write_text(f"species A, B\nparam a = 0.5\n-> A @ 1\nA -> @ 1\n"
                                   f"A => B [w = {w}]\nB -> @ 1\n")
    expect_2(["compile", "w.net"], capsys, "w.net:5:")


def test_logic_weights_in_0_1_and_expressions_still_compile(scratch, capsys):
    (scratch / "w.net").write_text("species A, B\nparam a = 0.5\n-> A @ 1\nA -> @ 1\n"
                                   "A => B [w = 0]\nA => B [w = a]\n=> B [w = 0.2*A]\nB -> @ 1\n")
    assert run(["compile", "w.net"], capsys)[0] == 0


def test_output_grid_of_too_many_values_is_refused(scratch, capsys, monkeypatch):
    from netdsl.chemistry import wellmixed
    monkeypatch.setattr(wellmixed, "MAX_OUTPUT_VALUES", 10)
    expect_2(["simulate", "models/graft.net", "--t-end", "1", "--dt", "0.1"], capsys,
             "11 output times x 3 species")


# ----------------------------------------------------------------------------- issue 29.1

def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("command, extra", [
    ("simulate", ["--out", "r"]),
    ("sweep", ["--grid", "growth.k_max=1,2", "--out", "s"]),
])
def test_a_misspelt_scene_key_is_an_error_in_every_command(scratch, capsys, command, extra):
    text = (scratch / "models" / "graft_case1.toml").read_text()
    (scratch / "models" / "typo.toml").write_text(text.replace("[growth]", "[growth]\ngian = 6.5"))
    err = expect_2([command, "models/typo.toml", *extra], capsys, "[growth.gian]",
                   "did you mean growth.gain?")
    _one_line(err)
    assert not (scratch / "r").exists() and not (scratch / "s").exists()


@pytest.mark.parametrize("option", [["--set", "growth.gian=2"], ["--grid", "growth.gian=1,2"]])
def test_a_misspelt_key_in_set_or_grid_is_an_error_before_any_run(scratch, capsys, option):
    command = "simulate" if option[0] == "--set" else "sweep"
    where = "[growth.gian]" if option[0] == "--set" else "--grid growth.gian=1: error: unknown"
    err = expect_2([command, "models/graft_case1.toml", *option, "--out", "o"], capsys,
                   where, "did you mean growth.gain?")
    _one_line(err)
    assert not (scratch / "o").exists()


# ----------------------------------------------------------------------------- issue 29.2

def _report(folder):
    return json.loads((folder / "run.json").read_text())


@pytest.mark.slow
def test_a_run_that_fails_before_its_first_output_never_blocks_its_rerun(scratch, capsys):
    """A pressure that cannot be carried fails in the ramp, before t = 0 is written: the
    folder says so (FAILED, run.json) and holds no series; the rerun runs (and fails the same
    way), and --resume points at a plain rerun, which is not refused."""
    argv = ["simulate", "models/aneurysm_case1.toml", "--resolution", "coarse", "--set",
            "boundary.pressure.value=50", "--out", "x"]
    first = expect_2(argv, capsys, "pressure ramp stopped at 0.859375 MPa of 50 MPa")
    out = scratch / "x"
    assert sorted(p.name for p in out.iterdir()) == ["FAILED", "run.json"]
    assert (out / "FAILED").read_text().startswith("pressure ramp stopped at 0.859375 MPa of 50 MPa")
    assert _report(out)["status"] == "failed" and _report(out)["last_output_time"] is None
    again = expect_2(argv, capsys, "pressure ramp stopped at 0.859375 MPa of 50 MPa")
    assert "earlier simulate" not in again
    # the same failure (the last Newton iteration of its message may differ between runs)
    assert first.splitlines()[-1].split("):")[0] == again.splitlines()[-1].split("):")[0]
    resume = expect_2(argv + ["--resume"], capsys, "no checkpoint",
                      "hint: run without --resume to start the run")
    assert "--overwrite" not in resume


FAILING = ["simulate", "models/graft_case1.toml", "--resolution", "coarse", "--set",
           "time.end=2", "--out", "g"]


def test_a_run_that_fails_midway_is_readable_says_so_and_is_rerun(scratch, capsys):
    """A growth gain that shrinks the tissue to nothing fails at t = 0.75: the outputs before
    it are readable, FAILED holds the message, and the same command (then a good gain) runs
    again without --overwrite."""
    import netdsl

    bad = FAILING + ["--set", "growth.gain=-50"]
    expect_2(bad, capsys, "growth stretch theta = -0.1241 <= 0 at t = 0.75 year")
    out = scratch / "g"
    assert (out / "FAILED").read_text().startswith("growth stretch theta = -0.1241 <= 0")
    assert _report(out)["status"] == "failed" and _report(out)["last_output_time"] == 0.5
    assert netdsl.read_run(out).times.tolist() == [0.0, 0.5]
    err = expect_2(bad, capsys, "replacing the failed run in g", "theta = -0.1241 <= 0")
    assert "earlier simulate" not in err
    assert run(FAILING, capsys)[0] == 0
    assert not (out / "FAILED").exists() and _report(out)["status"] == "completed"
    assert netdsl.read_run(out).times.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]


def test_hints_for_a_completed_run_do_not_offer_resume(scratch, capsys):
    scene = chem_scene(scratch)
    assert run(["simulate", scene, "--out", "r"], capsys)[0] == 0
    err = expect_2(["simulate", scene, "--out", "r"], capsys, "earlier simulate",
                   "hint: pass --overwrite to replace them, or choose another --out")
    assert "--resume" not in err
    (scratch / "r" / "checkpoint.npz").unlink()
    expect_2(["simulate", scene, "--out", "r", "--resume"], capsys, "no checkpoint",
             "hint: run without --resume and with --overwrite to start again")
    assert run(["simulate", scene, "--out", "r", "--overwrite"], capsys)[0] == 0


@pytest.mark.slow
def test_a_run_stopped_before_its_first_output_says_so_and_does_not_block(scratch):
    """SIGTERM in the pressure ramp (before t = 0 is written): the message does not offer
    --resume (there is no checkpoint), and the folder does not block a rerun. The coarse ramp
    of 10,000 steps (about 15 s) is still running when the signal comes 3 s after the plan (a
    diverging pressure could end the run first; a reference mesh's set-up could outlast 1 s)."""
    argv = [sys.executable, "-m", "netdsl", "simulate", "models/aneurysm_case1.toml",
            "--resolution", "coarse", "--set", "boundary.pressure.ramp_steps=10000",
            "--out", "z"]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:                 # the plan is printed before the ramp starts
        if line.strip().startswith("time:"):
            break
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 143
    err = proc.stderr.read()
    assert "interrupted by SIGTERM before the first output; nothing to resume: rerun to " \
           "start" in err and "--resume" not in err, err
    assert sorted(p.name for p in (scratch / "z").iterdir()) == ["run.json"]
    assert json.loads((scratch / "z" / "run.json").read_text())["status"] == "interrupted"
    assert main(["simulate", "models/aneurysm_case1.toml", "--resolution", "coarse", "--set",
                 "time.end=0.5", "--out", "z"]) == 0
