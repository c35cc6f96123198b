"""Benchmark the strain energies: HGO against neo-Hookean on the aneurysm tube, and the compile
time of a user energy; prints a table.

    .venv/bin/python benchmarks/materials.py [--resolution reference] [--end 8] [--repeat 2]

Run rows: `netdsl simulate models/aneurysm_case1.toml` as a child process, the neo-Hookean
(the scene as it is) and HGO (±29° helical fibres, k1 = 1 MPa, kappa = 0.1, the matrix of the
neo-Hookean) alternately, `--repeat` times each, so both see the same load of the shared
machine. Each row: the child's CPU time (user + system, from os.wait4), its wall time, the
1-minute load average before and after, Newton iterations and the mechanics assembly and solve
seconds of its run.json. The ratio row divides the median CPU times (issue 15: HGO at most
1.3x the neo-Hookean). One short coarse run of each first fills the code caches (law,
element, pressure and chemistry kernels), so no timed run compiles.
Compile rows: a user energy in a new process, the imports (numba, the scikit-fem backend)
and then the law: from parsing the energy to the first assembly, vertex fields and extremes of
a small scikit-fem mechanics (sympy derivation, numba compilation of the
law and of the element kernels), with an empty NETDSL_CACHE (cold) and again with that cache
(cached); target cold < 15 s, cached < 1 s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "models" / "aneurysm_case1.toml"
HGO = {"material.model": '"holzapfel-gasser-ogden"', "material.a0": '"helical:29"',
       "material.k1": "1.0", "material.kappa": "0.1"}
USER_ENERGY = ("c1*(I1 - 3) - 2*c1*log(J) + K/2*log(J)^2 + q*(I4 - 1)^2*step(I4 - 1)"
               " + r*(I1 - 3)^2")
COMPILE = f"""
import time
t0, c0 = time.perf_counter(), time.process_time()
import numba
from backends.skfem import GrowthMechanics
from netdsl.mechanics import directions, laws
from netdsl.meshes import graft_mesh
t1, c1 = time.perf_counter(), time.process_time()
law = laws.user_energy({USER_ENERGY!r}, c1=1.6667, K=1.0, q=0.3, r=0.05)
mesh = graft_mesh(1, 1, 1)
a0 = directions.parse_direction("axial", key="a0")
mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, law=law, fibres=(a0, None))
mech.assemble(mech.u)                      # first calls: numba compiles every kernel
mech.vertex_fields()
mech.extremes()
print(t1 - t0, time.perf_counter() - t1, time.process_time() - c1)
"""


def run_case(name: str, settings: dict, resolution: str, end: float, out: Path) -> dict:
    sets = [a for k, v in {**settings, "time.end": str(end), "time.output_every": str(end)}
            .items() for a in ("--set", f"{k}={v}")]
    args = [sys.executable, "-m", "netdsl", "simulate", str(SCENE), "--resolution", resolution,
            "--out", str(out), "--overwrite", *sets]
    load0 = os.getloadavg()[0]
    before = os.times()
    t0 = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    after = os.times()
    if proc.returncode:
        raise SystemExit(f"{name} failed:\n{proc.stderr[-2000:]}")
    report = json.loads((out / "run.json").read_text())
    timings = report["timings_s"]
    return {"law": name, "cpu": (after.children_user - before.children_user)
            + (after.children_system - before.children_system), "wall": wall,
            "load": (load0, os.getloadavg()[0]), "newton": report["newton_iterations"],
            "assembly": timings.get("mechanics: assembly", 0.0),
            "solve": timings.get("mechanics: solve", 0.0)}


def compile_times() -> list[tuple[str, float, float, float]]:
    """(row, import wall s, law wall s, law CPU s) of the user energy cold and cached, each in
    a new process; "law" is from parsing the energy to the kernels' first calls."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NETDSL_CACHE": cache, "PYTHONPATH": str(ROOT)}
        for label in ("cold (empty NETDSL_CACHE)", "cached"):
            proc = subprocess.run([sys.executable, "-c", COMPILE], capture_output=True,
                                  text=True, env=env, cwd=ROOT)
            if proc.returncode:
                raise SystemExit(proc.stderr[-2000:])
            rows.append((label, *map(float, proc.stdout.split()[-3:])))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="reference")
    ap.add_argument("--end", type=float, default=8.0, help="end time (year)")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, settings in (("neo-hookean", {}), ("hgo", HGO)):   # warm every code cache
            run_case(name, settings, "coarse", 0.05, Path(tmp) / f"warm-{name}")
        for i in range(args.repeat):
            for name, settings in (("neo-hookean", {}), ("hgo", HGO)):
                row = run_case(name, settings, args.resolution, args.end,
                               Path(tmp) / f"{name}{i}")
                rows.append(row)
                print(f"  {name} run {i + 1}: CPU {row['cpu']:.1f} s", file=sys.stderr,
                      flush=True)
    print(f"aneurysm case 1, {args.resolution} mesh, t_end {args.end:g} year, "
          f"{os.cpu_count()} CPUs")
    print(f"{'law':<12}{'CPU s':>9}{'wall s':>9}{'load 1m':>14}{'Newton':>8}"
          f"{'assembly s':>12}{'solve s':>9}")
    for r in rows:
        print(f"{r['law']:<12}{r['cpu']:>9.1f}{r['wall']:>9.1f}"
              f"{r['load'][0]:>7.2f}->{r['load'][1]:<5.2f}{r['newton']:>8d}"
              f"{r['assembly']:>12.1f}{r['solve']:>9.1f}")
    median = {n: statistics.median(r["cpu"] for r in rows if r["law"] == n)
              for n in ("neo-hookean", "hgo")}
    print(f"HGO / neo-Hookean CPU time (medians): {median['hgo'] / median['neo-hookean']:.2f} "
          "(target <= 1.3)")
    print(f"\n{'user energy compile':<28}{'imports s':>10}{'law wall s':>11}{'law CPU s':>10}")
    for label, imports, wall, cpu in compile_times():
        print(f"{label:<28}{imports:>10.2f}{wall:>11.2f}{cpu:>10.2f}")


if __name__ == "__main__":
    main()
