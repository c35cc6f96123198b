"""`netdsl sweep` on a local cluster of 2 workers with coarse scenes and short runs: variants
equal plain `netdsl simulate` runs bit for bit, failures are rows, a killed worker's variant
is rerun, --reuse runs nothing, bad input exits 2 with one line."""

import csv
import io
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from netdsl import sweep
from netdsl.errors import NetdslError
from netdsl.executor import SINGLE_THREAD_ENV, Executor
from netdsl.output import variants

ROOT = Path(__file__).resolve().parents[2]
NETDSL = str(Path(sys.executable).with_name("netdsl"))
GRAFT = str(ROOT / "models" / "graft_case1.toml")
ANEURYSM = str(ROOT / "models" / "aneurysm_case1.toml")
SHORT = {"mesh.resolution": '"coarse"', "time.end": "0.4", "time.output_every": "0.2"}


@pytest.fixture(scope="module")
def executor():
    with Executor(workers=2, quiet=True) as ex:
        yield ex


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def test_parse_grid_and_variants():
    grid = sweep.parse_grid(["Dc=0,1e-5", 'mesh.bias="none","center"',
                             "growth.direction=[0,0,1],[1,0,0]"])
    assert grid == {"Dc": ["0", "1e-5"], "mesh.bias": ['"none"', '"center"'],
                    "growth.direction": ["[0,0,1]", "[1,0,0]"]}
    points = sweep.variants({"a": ["1", "2"], "b": ["x", "y"]})
    assert points == [{"a": "1", "b": "x"}, {"a": "1", "b": "y"}, {"a": "2", "b": "x"},
                      {"a": "2", "b": "y"}]
    assert sweep.variants({"a": ["1", "2"], "b": ["x", "y"]}, zip_lists=True) == \
        [{"a": "1", "b": "x"}, {"a": "2", "b": "y"}]
    assert sweep.variant_name({"mesh.bias": '"none"', "Dc": "1e-5"}) == "mesh.bias=none_Dc=1e-5"
    for bad in (["Dc="], ["Dc=1,,2"], ["Dc"], ["Dc=1", "Dc=2"]):
        with pytest.raises(NetdslError):
            sweep.parse_grid(bad)
    with pytest.raises(NetdslError, match="--zip"):
        sweep.variants({"a": ["1", "2"], "b": ["x"]}, zip_lists=True)


@pytest.mark.slow
def test_four_variants_equal_plain_runs_to_the_last_bit_and_reuse_runs_nothing(
        executor, tmp_path):
    out = tmp_path / "sweep"
    grid = {"kdC": ["0.25", "0.5"], "time.dt": ["0.2", "0.1"]}
    log = io.StringIO()
    rows = sweep.run_sweep(GRAFT, grid, out, settings=SHORT, executor=executor, plot=True,
                           log=log)
    shown = log.getvalue().splitlines()       # a line per variant, then the progress bar
    assert len(shown) == 8 and shown[0].startswith("  kdC=") and ": ok, " in shown[0]
    assert re.fullmatch(r"\[#{7}\.{23}\] 1/4 variants, \d+ s, about \d+ s left", shown[1])
    assert re.fullmatch(r"\[#{30}\] 4/4 variants, \d+ s", shown[7])
    assert [(r["kdC"], r["time.dt"], r["status"]) for r in rows] == [
        ("0.25", "0.2", "ok"), ("0.25", "0.1", "ok"), ("0.5", "0.2", "ok"), ("0.5", "0.1", "ok")]
    table = _rows(out / "sweep.csv")
    assert list(table[0])[:7] == ["kdC", "time.dt", *sweep.FIXED_COLUMNS]
    assert all(float(r["t"]) == 0.4 and float(r["theta_max"]) > 1 for r in table)
    assert float(table[0]["peak_mb"]) > 50 and float(table[0]["wall_s"]) > 0
    png = (out / "sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    # the plotted profiles: along X on the top face, and C's extremes at every output time
    result = json.loads((out / rows[0]["folder"] / "variant.json").read_text())["result"]
    assert 0 < result["cpu_s"] and 0 < result["run_s"] < result["wall_s"]
    assert result["error"] == "" and result["newton_iterations"] > 0
    profile = result["profile"]
    assert profile["axis"] == "X" and len(profile["x"]) == len(profile["C"]) > 2
    history = profile["history"]
    assert history["species"] == "C" and history["t"] == [0.0, 0.2, 0.4]
    assert np.all(np.array(history["min"]) <= np.array(history["max"]))
    assert history["max"][-1] == pytest.approx(float(table[0]["C_max"]), rel=1e-12)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]     # no partial left
    # the same variants as plain `netdsl simulate` runs, single-threaded like a worker
    env = {**os.environ, **SINGLE_THREAD_ENV}
    procs = {}
    for r in rows:
        sets = [f"--set={k}={v}" for k, v in {**SHORT, "kdC": r["kdC"],
                                              "time.dt": r["time.dt"]}.items()]
        plain = tmp_path / f"plain_{r['folder']}"
        procs[r["folder"]] = (plain, subprocess.Popen(
            [NETDSL, "simulate", GRAFT, *sets, "--out", str(plain)], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
    for folder, (plain, proc) in procs.items():
        assert proc.wait(timeout=120) == 0, proc.stderr.read().decode()
        a, b = _datasets(out / folder / "fields.h5"), _datasets(plain / "fields.h5")
        assert a.keys() == b.keys() and len(a) > 10
        for name in a:
            assert np.array_equal(a[name], b[name]), (folder, name)
        assert (out / folder / "summary.csv").read_bytes() == (plain / "summary.csv").read_bytes()
    # --reuse: nothing runs (an executor that would fail if used), same table
    stamps = {p.name: (p / "fields.h5").stat().st_mtime_ns for p in out.iterdir() if p.is_dir()}
    before = (out / "sweep.csv").read_text()

    class NoRuns:
        def run(self, fn, tasks):
            raise AssertionError(f"--reuse ran {list(tasks)}")

    again = sweep.run_sweep(GRAFT, grid, out, settings=SHORT, executor=NoRuns(), reuse=True)
    assert [r["status"] for r in again] == ["ok"] * 4
    assert (out / "sweep.csv").read_text() == before
    assert {n: (out / n / "fields.h5").stat().st_mtime_ns for n in stamps} == stamps
    # launched as a subprocess per task (the --mpi path; here the launcher is `env`)
    os.environ["NETDSL_MPIEXEC"] = "env NETDSL_RANKS={n}"
    try:
        launched = sweep.run_sweep(GRAFT, {"kdC": ["0.5"], "time.dt": ["0.1"]},
                                   tmp_path / "launched", settings=SHORT, executor=executor,
                                   mpi=1, plot=False)
    finally:
        del os.environ["NETDSL_MPIEXEC"]
    assert launched[0]["status"] == "ok", launched[0]["error"]
    a = _datasets(tmp_path / "launched" / "kdC=0.5_time.dt=0.1" / "fields.h5")
    b = _datasets(out / "kdC=0.5_time.dt=0.1" / "fields.h5")
    assert all(np.array_equal(a[k], b[k]) for k in b)
    # a changed setting is not reused
    record = json.loads((out / "kdC=0.5_time.dt=0.1" / "variant.json").read_text())
    assert record["settings"]["kdC"] == "0.5" and len(record["scene_sha256"]) == 64
    assert variants.saved_result(out / "kdC=0.5_time.dt=0.1",
                              {**{k: v for k, v in record.items() if k != "result"},
                               "settings": {**record["settings"], "time.end": "0.6"}}) is None


def test_a_failed_variant_is_a_row_and_a_killed_worker_is_rerun(executor, tmp_path):
    out = tmp_path / "sweep"
    settings = {**SHORT, "time.end": "2", "time.output_every": "0.5"}
    # 50 MPa on the inner surface fails at run time, in the first step of the pressure ramp
    grid = {"boundary.pressure.value": ["0.016", "50", "0.01"]}
    killed = {}

    def kill_first_running():
        try:
            _kill_first_running()
        except Exception as err:  # noqa: BLE001 - e.g. the sweep ended first
            killed.setdefault("error", repr(err))

    def _kill_first_running():
        deadline = time.time() + 60
        while time.time() < deadline and not killed and not finished:
            busy = [w for w, keys in executor.client.processing().items() if keys]
            partial = [p for p in out.glob(".*.partial")] if out.exists() else []
            if busy and partial:
                time.sleep(0.2)               # well inside the run
                running = [w for w, keys in executor.client.processing().items() if keys]
                if not running:               # that run ended meanwhile: wait for the next
                    continue
                pids = executor.worker_pids()
                os.kill(pids[running[0]], signal.SIGKILL)
                killed["worker"] = running[0]
            time.sleep(0.05)

    finished = []
    killer = threading.Thread(target=kill_first_running)
    killer.start()
    try:
        rows = sweep.run_sweep(ANEURYSM, grid, out, settings=settings, executor=executor)
    finally:
        finished.append(True)
        killer.join()
    assert "worker" in killed, f"no worker was killed: {killed}"
    key = "boundary.pressure.value"
    status = {r[key]: r for r in rows}
    assert status["0.016"]["status"] == "ok" and status["0.01"]["status"] == "ok"
    assert status["50"]["status"] == "failed"
    assert "pressure ramp stopped at 0.859375 MPa of 50 MPa" in status["50"]["error"]
    table = _rows(out / "sweep.csv")
    assert [r[key] for r in table] == ["0.016", "50", "0.01"]
    assert table[1]["status"] == "failed" and "pressure ramp stopped at" in table[1]["error"]
    assert float(table[0]["thickness_z0"]) > 0 and float(table[0]["inner_radius_z0"]) > 0.5
    assert (out / f"{key}=50" / variants.FAILED_FILE).read_text().strip() == table[1]["error"]
    for folder in (f"{key}=0.016", f"{key}=0.01"):
        assert (out / folder / "summary.csv").is_file()
        assert json.loads((out / folder / "variant.json").read_text())["result"]["status"] == "ok"
    assert not list(out.glob(".*"))
    # the cluster has its two workers again
    deadline = time.time() + 30
    while len(executor.worker_pids()) < 2 and time.time() < deadline:
        time.sleep(0.2)


def test_a_value_the_model_refuses_exits_2_before_any_variant_runs(tmp_path, capsys):
    from netdsl.cli.main import main

    out = tmp_path / "s"
    assert main(["sweep", ANEURYSM, "--grid", "kd=1,-1", "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert "kd=-1" in lines[0] and "negative rate constant (kd = -1)" in lines[0], lines
    assert "aneurysm.net:19" in lines[0], lines        # where kd is declared
    assert not (out / "kd=1").exists() and not list(tmp_path.rglob("*.partial"))


@pytest.mark.parametrize("args, message", [
    (["--grid", "nonsense=1,2"], "not a scene key nor a parameter"),
    (["--grid", "time.nonsense=1,2"], "unknown key"),
    (["--grid", "Dm="], "empty value list"),
    (["--grid", "Dm=0,1e-5", "--zip", "--grid", "c_max=1"], "--zip needs lists of one length"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, message):
    from netdsl.cli.main import main

    start = time.perf_counter()
    assert main(["sweep", ANEURYSM, *args, "--out", str(tmp_path / "s")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert time.perf_counter() - start < 10


def test_an_unreachable_scheduler_exits_2_with_one_line_within_seconds(tmp_path):
    start = time.perf_counter()
    proc = subprocess.run([NETDSL, "sweep", ANEURYSM, "--grid", "Dm=0,1e-5", "--scheduler",
                           "tcp://127.0.0.1:9", "--scheduler-timeout", "2", "--out",
                           str(tmp_path / "s")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Dask scheduler answered within 2 s" in lines[0], lines
    assert time.perf_counter() - start < 20       # interpreter start-up + the 2 s timeout
