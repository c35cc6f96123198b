"""Speed of the many-run commands (issue 14); prints a table.

    .venv/bin/python benchmarks/sweep_speed.py sobol [--report]   # seconds; docs/reports/sensitivity.md
    .venv/bin/python benchmarks/sweep_speed.py sweep [--resolution reference] [--t-end 8] [--report]

sobol: a 1,024-sample Sobol analysis (1024 x (2*4 + 2) = 10,240 steady states) of
models/aneurysm.net's MMP with 4 varied parameters (kd, c_max and the Hill defaults n_hill,
ec50), the CLI command end to end in a new process (imports, model load, kernels, SALib
sampling, the batched Newton in this process, SALib analysis, the output files and the
plot). Cold = an empty kernel cache directory (NETDSL_CACHE), warm = the same again; wall and
CPU time of the process and the load average before it. Target: under 10 s.

sweep: the MMP/TIMP diffusivity sweep of aneurysm case 1 (Dm = 0, 1e-5, 1e-4, 1e-3) at the
given resolution. "serial" runs the 4 variants one after another on one single-threaded worker
and sums each variant's task wall time; "dask, 2 workers" is the wall time of ``run_sweep``
on a 2-worker LocalCluster (cluster start-up excluded, its worker processes new); "old pool"
runs the same task function in the ProcessPoolExecutor that ``netdsl study`` used before
(spawned processes, max_tasks_per_child=1, 2 at once). Target: dask <= 1.2 x serial / 2.
Every run is single-threaded (NUMBA/OMP/OPENBLAS/MKL_NUM_THREADS=1). Each row gives the
summed CPU time of its tasks and the load average during it: the machine must be otherwise
idle for the ratio to mean anything (the CPU times tell how far it was not).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from netdsl.sweep import Sampler

from report import run_and_report

ROOT = Path(__file__).resolve().parents[1]

SOBOL = ["sensitivity", str(ROOT / "models" / "aneurysm.net"), "--observe", "MMP",
         "--at-equilibrium", "--vary", "kd=0.5:2", "--vary", "c_max=0.3:0.7",
         "--vary", "n_hill=1.1:1.4", "--vary", "ec50=0.4:0.52", "--samples", "1024"]


def bench_sobol() -> None:
    shown = " ".join(["netdsl sensitivity models/aneurysm.net", *SOBOL[2:], "--out DIR"])
    print(f"| `{shown}` | wall (s) | CPU (s) | load before |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        env = {**os.environ, "NETDSL_CACHE": cache}
        for label in ("cold (empty NETDSL_CACHE)", "warm (same cache)"):
            load = os.getloadavg()[0]
            cpu0 = _children_cpu()
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "netdsl", *SOBOL, "--out", out, "--overwrite"],
                           env=env,
                           check=True, capture_output=True)
            wall = time.perf_counter() - start
            print(f"| {label} | {wall:.2f} | {_children_cpu() - cpu0:.2f} | {load:.2f} |")


def _children_cpu() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


class LoadSampler(Sampler):
    """The 1-minute load average every 5 s while in the block: mean and max."""

    def __init__(self):
        super().__init__(lambda: os.getloadavg()[0], 5.0)

    def __str__(self):
        return f"{self.mean:.1f} (max {self.peak:.1f})"


def bench_sweep(resolution: str, t_end: float | None) -> None:
    from netdsl.executor import SINGLE_THREAD_ENV, Executor
    from netdsl.sweep import run_scene_variant, run_sweep

    os.environ.update(SINGLE_THREAD_ENV)
    scene = str(ROOT / "models" / "aneurysm_case1.toml")
    settings = {"mesh.resolution": f'"{resolution}"' if not resolution.isdigit() else resolution}
    if t_end is not None:
        settings.update({"time.end": repr(t_end), "time.output_every": repr(t_end)})
    grid = {"Dm": ["0", "1e-5", "1e-4", "1e-3"]}
    rows = []            # label, wall (s), CPU of the tasks (s), load during it
    with tempfile.TemporaryDirectory() as tmp:
        with Executor(workers=1, quiet=True) as ex:           # warm the numba cache
            run_sweep(scene, {"Dm": ["0"]}, Path(tmp) / "warm", plot=False, executor=ex,
                      settings={**settings, "time.end": "0.1", "time.output_every": "0.1"},
                      log=None)
        with Executor(workers=1, quiet=True) as ex, LoadSampler() as load:
            start = time.perf_counter()
            serial = run_sweep(scene, grid, Path(tmp) / "serial", settings=settings,
                               executor=ex, plot=False, log=None)
            serial_wall = time.perf_counter() - start
        total = sum(r["wall_s"] for r in serial)
        serial_cpu = _task_cpu(Path(tmp) / "serial")
        rows.append(("serial, 1 worker: sum of task walls", total, serial_cpu, load))
        rows.append(("serial, 1 worker: wall", serial_wall, serial_cpu, load))
        with Executor(workers=2, quiet=True) as ex, LoadSampler() as load:
            start = time.perf_counter()
            run_sweep(scene, grid, Path(tmp) / "dask", settings=settings, executor=ex,
                      plot=False, log=None)
            dask_wall = time.perf_counter() - start
        rows.append(("dask, 2 workers: wall", dask_wall, _task_cpu(Path(tmp) / "dask"), load))
        (Path(tmp) / "pool").mkdir()
        with LoadSampler() as load:
            start = time.perf_counter()
            with ProcessPoolExecutor(max_workers=2, mp_context=get_context("spawn"),
                                     max_tasks_per_child=1) as pool:
                futs = [pool.submit(run_scene_variant, scene, {**settings, "Dm": v},
                                    str(Path(tmp) / "pool" / f"Dm={v}")) for v in grid["Dm"]]
                for f in as_completed(futs):
                    assert f.result()["status"] == "ok"
            pool_wall = time.perf_counter() - start
        rows.append(("old pool (spawn, max_tasks_per_child=1), 2 at once: wall", pool_wall,
                     _task_cpu(Path(tmp) / "pool"), load))
    print(f"| aneurysm case 1, Dm sweep x 4, resolution {resolution}"
          f"{'' if t_end is None else f', time.end {t_end:g}'} | wall (s) | CPU of the tasks "
          "(s) | load average (1 min) during it |\n|---|---|---|---|")
    for label, wall, cpu, load in rows:
        print(f"| {label} | {wall:.1f} | {cpu:.1f} | {load} |")
    print(f"| dask wall / (serial sum / 2) | {dask_wall / (total / 2):.2f} (target <= 1.2) | | |")


def _task_cpu(folder: Path) -> float:
    """The summed CPU time (s) of the variants in a sweep folder (their variant.json)."""
    import json

    return sum(json.loads(p.read_text())["result"]["cpu_s"]
               for p in folder.glob("*/variant.json"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["sobol", "sweep"])
    parser.add_argument("--resolution", default="reference")
    parser.add_argument("--t-end", type=float, default=None)
    args = parser.parse_args()
    if args.what == "sobol":
        bench_sobol()
    else:
        bench_sweep(args.resolution, args.t_end)


if __name__ == "__main__":
    if "sobol" in sys.argv:
        run_and_report(main, "sensitivity", "Speed of a network's global sensitivity analysis")
    else:
        run_and_report(main, "sweeps", "Speed of a sweep: serial, Dask and a process pool")
