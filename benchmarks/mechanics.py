"""Convergence of the mechanics verification problems (benchmarks/mechanics_cases.py).

    .venv/bin/python benchmarks/mechanics.py [--backends skfem,dolfinx] [--full] [--report]

Each row is one `netdsl simulate` of a mechanics-only scene in a child process, at the default
ramp and Newton settings: the probe's displacement at full load (probes.csv), its error
against the closed form where one exists, the Newton iterations and mechanics seconds (run.json)
and the child's wall time (the first row of a law also compiles its kernels). Beam: the Land et al. (2015) cantilever, P2, 10x1x1 to 40x4x4 hexes (to
60x6x6 with --full), K/C = 30, 100, 1000, 10000, mixed and displacement formulations. Cylinder: the
built-in tube octant in plane strain at three levels, K/mu = 1e2 ... 1e4, against the
incompressible closed form. Uniaxial: one block, against its compressible closed form (a
homogeneous deformation: exact on any mesh). With --report the tables go to
docs/reports/mechanics.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mechanics_cases as cases
from report import write_report

ROOT = Path(__file__).resolve().parents[1]
NETDSL = [sys.executable, "-m", "netdsl"]


def run(scene_text: str, backend: str) -> dict:
    """Simulate one scene; its last probe rows {name: row}, run.json and wall time (s)."""
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "scene.toml"
        scene.write_text(scene_text)
        t0 = time.perf_counter()
        done = subprocess.run([*NETDSL, "simulate", str(scene), "--out", f"{tmp}/out",
                               "--backend", backend], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if done.returncode:
            return {"error": (done.stderr.strip().splitlines() or ["?"])[-1], "wall": wall}
        with open(Path(tmp) / "out" / "probes.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        last = max(float(r["t"]) for r in rows)
        probes = {r["probe"]: r for r in rows if float(r["t"]) == last}
        report = json.loads((Path(tmp) / "out" / "run.json").read_text())
    return {"probes": probes, "run": report, "wall": wall}


def _counts(result: dict) -> str:
    report = result["run"]
    mechanics = report.get("timings_s", {}).get("mechanics", float("nan"))
    return f"{report.get('newton_iterations', '?')} | {mechanics:.2f}"


def beam_table(backend: str, full: bool) -> str:
    meshes = [[10, 1, 1], [20, 2, 2], [40, 4, 4]] + ([[60, 6, 6]] if full else [])
    lines = ["| hexes | formulation | K/C | tip uz (mm) | Newton | mechanics (s) | wall (s) |",
             "|---|---|---|---|---|---|---|"]
    for divisions in meshes:
        for formulation in ("mixed", "displacement"):
            for ratio in (30, 100, 1000, 10000):
                r = run(cases.beam_scene(divisions, ratio, formulation), backend)
                value = (f"{float(r['probes']['tip']['uz']):.4f} | {_counts(r)}"
                         if "probes" in r else f"failed: {r['error']} | | ")
                lines.append(f"| {'x'.join(map(str, divisions))} | {formulation} | {ratio} | "
                             f"{value} | {r['wall']:.1f} |")
                print(lines[-1], flush=True)
    return "\n".join(lines)


def cylinder_table(backend: str, full: bool) -> str:
    c1, pressure = 0.05, 0.01
    exact = cases.cylinder_inner_radius(2 * c1, pressure, 0.5, 0.65)
    lines = [f"Incompressible closed form: inner radius {exact:.6f} mm (mu = {2 * c1} MPa, "
             f"p = {pressure} MPa).", "",
             "| level | formulation | K/mu | inner radius (mm) | error (mm) | Newton | mechanics (s) "
             "| wall (s) |", "|---|---|---|---|---|---|---|---|"]
    for level in ("coarse", "reference") + (("fine",) if full else ()):
        for formulation in ("mixed", "displacement"):
            for ratio in (1e2, 1e3, 1e4):
                r = run(cases.cylinder_scene(level, c1, ratio * 2 * c1, pressure, formulation),
                        backend)
                if "probes" in r:
                    a = 0.5 + float(r["probes"]["inner"]["ux"])
                    value = f"{a:.6f} | {a - exact:.2e} | {_counts(r)}"
                else:
                    value = f"failed: {r['error']} | | | "
                lines.append(f"| {level} | {formulation} | {ratio:g} | {value} | "
                             f"{r['wall']:.1f} |")
                print(lines[-1], flush=True)
    return "\n".join(lines)


def uniaxial_table(backend: str) -> str:
    c1, K, pressure = 0.5, 500.0, 0.3
    l1, l2 = cases.uniaxial_stretches(c1, K, pressure)
    lines = ["| formulation | ux of (1,1,1) | closed form | error |", "|---|---|---|---|"]
    for formulation in ("mixed", "displacement"):
        r = run(cases.uniaxial_scene([2, 2, 2], c1, K, pressure, formulation), backend)
        ux = float(r["probes"]["corner"]["ux"]) if "probes" in r else float("nan")
        lines.append(f"| {formulation} | {ux:.10f} | {l1 - 1:.10f} | {ux - (l1 - 1):.1e} |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", default="skfem", help="comma-separated backends")
    parser.add_argument("--full", action="store_true", help="add the finest meshes")
    parser.add_argument("--report", action="store_true", help="write docs/reports/mechanics.md")
    args = parser.parse_args(argv)
    body = []
    for backend in args.backends.split(","):
        body += [f"## Land et al. (2015) cantilever, Guccione law, P2 ({backend})", "",
                 beam_table(backend, args.full), "",
                 f"## Thick-walled cylinder in plane strain, isochoric neo-Hookean, P2 "
                 f"({backend})", "", cylinder_table(backend, args.full), "",
                 f"## Uniaxial block (homogeneous; c1 = 0.5, K = 500 MPa, p = 0.3 MPa), 2x2x2, "
                 f"P2 ({backend})", "", uniaxial_table(backend), ""]
    if args.report:
        print(write_report("mechanics", "Mechanics verification", "\n".join(body)))


if __name__ == "__main__":
    main()
