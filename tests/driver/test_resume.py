"""Interrupted runs: finished outputs stay readable, and --resume matches an uninterrupted run."""

import csv
import os
import signal
import subprocess
import sys
import time

import meshio
import numpy as np
import pytest

from netdsl.cli import main

# long enough (25 outputs of 50 steps each, some 3 s) that the signals below land while the
# run is still stepping (with the paper's dt = 0.05 the coarse run took 0.3 s, and a busy
# machine could let it finish before the signal)
ARGS = ["models/graft_case2.toml", "--resolution", "coarse", "--set", "time.end=6.0",
        "--set", "time.output_every=0.25", "--set", "time.dt=0.005"]
OUTPUTS = 25


def rows(folder):
    with open(folder / "summary.csv") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def readable_steps(folder):
    with meshio.xdmf.TimeSeriesReader(str(folder / "fields.xdmf")) as reader:
        reader.read_points_cells()
        return [reader.read_data(k)[0] for k in range(reader.num_steps)]


def wait_for_rows(folder, count, proc, timeout=300):
    start = time.time()
    while time.time() - start < timeout:
        if (folder / "summary.csv").exists() and len(rows(folder)) >= count:
            return
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    raise AssertionError("run made no progress")


@pytest.mark.slow
def test_kill_and_resume_matches_an_uninterrupted_run(tmp_path):
    reference, broken = tmp_path / "reference", tmp_path / "broken"
    assert main(["simulate", *ARGS, "--out", str(reference)]) == 0
    expected = rows(reference)
    assert len(expected) == OUTPUTS

    cmd = [sys.executable, "-m", "netdsl", "simulate", *ARGS, "--out", str(broken)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    wait_for_rows(broken, 3, proc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 143
    done = len(rows(broken))
    assert 3 <= done < OUTPUTS and len(readable_steps(broken)) == done

    proc = subprocess.Popen(cmd + ["--resume"], stderr=subprocess.PIPE, text=True)
    wait_for_rows(broken, done + 1, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    done = len(rows(broken))
    # SIGKILL cannot be deferred: it may land between the fields' append and the summary's,
    # so the fields may hold one output more (each file complete; --resume rewinds both)
    assert len(readable_steps(broken)) in (done, done + 1)

    assert main(["simulate", *ARGS, "--out", str(broken), "--resume"]) == 0
    got = rows(broken)
    assert [r["t"] for r in got] == [r["t"] for r in expected]
    # A resumed run starts with a fresh factorization of the tangent where the uninterrupted
    # one reuses a kept factor, so the two agree to the Newton tolerance, not to the last bit
    # (differences up to 5e-9 of a column's largest value seen, in tr σ max).
    for k in expected[0]:
        a, b = np.array([r[k] for r in got]), np.array([r[k] for r in expected])
        assert np.abs(a - b).max() <= 1e-7 * max(np.abs(b).max(), 1e-30), k
    assert readable_steps(broken) == readable_steps(reference)


def _interrupted_run(tmp_path, monkeypatch, args, outputs):
    """An uninterrupted run of `args` and one interrupted (SIGTERM) after `outputs` outputs:
    (reference folder, broken folder)."""
    from netdsl.driver import manager
    from netdsl.errors import Interrupted

    reference, broken = tmp_path / "reference", tmp_path / "broken"
    assert main(["simulate", *args, "--out", str(reference)]) == 0
    saved, save = [], manager.Checkpoint.save

    def interrupting_save(self, stepper, step, write):
        save(self, stepper, step, write)
        saved.append(step)
        if len(saved) == outputs:
            raise Interrupted("interrupted by the test", signum=signal.SIGTERM)

    monkeypatch.setattr(manager.Checkpoint, "save", interrupting_save)
    assert main(["simulate", *args, "--out", str(broken)]) != 0
    monkeypatch.undo()
    assert len(rows(broken)) == outputs
    return reference, broken


def _resumed_matches(args, reference, broken, tolerance):
    assert main(["simulate", *args, "--out", str(broken), "--resume"]) == 0
    got, expected = rows(broken), rows(reference)
    assert [r["t"] for r in got] == [r["t"] for r in expected]
    for k in expected[0]:
        a, b = np.array([r[k] for r in got]), np.array([r[k] for r in expected])
        assert np.abs(a - b).max() <= tolerance * max(np.abs(b).max(), 1e-30), k


def test_a_two_way_error_controlled_run_resumes_to_the_same_answer(tmp_path, monkeypatch):
    """TR-BDF2 with error control (the controller's state, the mechanics history with the
    driving species for the local response) goes through the checkpoint: interrupted after the
    8th output and resumed, graft case 2 matches the uninterrupted run to the tolerance (the
    resumed mechanics starts from a fresh factorization, so its Newton iterates stop elsewhere
    within Newton's error target of 1e-2·rtol of ‖u‖, and the step sizes, chosen from error
    estimates that see those iterates, follow another sequence: measured 4.5e-4 of A_min's
    scale; 1.5e-4 with a 1e-3·rtol target, under 1e-5 with 1e-4·rtol)."""
    args = ARGS + ["--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3"]
    reference, broken = _interrupted_run(tmp_path, monkeypatch, args, 8)
    _resumed_matches(args, reference, broken, 1e-3)
