"""The paper's diffusivity studies as `netdsl sweep` runs; writes docs/reports/studies.md.

    .venv/bin/python benchmarks/paper_studies.py [--resolution reference] [--workers 2]
        [--studies graft aneurysm aneurysm_mm2s hill] [--out runs/studies] [--report [FILE.md]]

- graft: graft case 1, Dc = 0, 1e-5, 1e-4, 1e-3 mm²/year (A, B and C diffuse);
- aneurysm: aneurysm case 1 with the paper's six MMP/TIMP diffusivities read as mm²/year;
- aneurysm_mm2s: the same values read as mm²/s (3.156e-3 ... 3.156 mm²/year), on the coarse
  mesh;
- hill: Sobol indices of the aneurysm network's steady MMP at TGFb = 0.5 in its Hill
  parameters and decay rate (`netdsl sensitivity`, 10,240 steady states).

Each study's table is the final row of every variant (sweep.csv) and its sweep.png, copied next
to the report (`img/`). Reference resolution takes about half an hour on 2 workers.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import subprocess
import sys
import time
from pathlib import Path

from report import ROOT, write_report

REPORT = ROOT / "docs" / "reports" / "studies.md"

#: name -> (scene, grid, columns of the final state to report, fixed resolution or None)
STUDIES = {
    "graft": ("graft_case1", "Dc=0,1e-5,1e-4,1e-3",
              ["theta_min", "theta_max", "J_max", "C_min", "C_max"], None),
    "aneurysm": ("aneurysm_case1", "Dm=0,1e-10,1e-9,1e-8,1e-7,1e-5",
                 ["theta_min", "theta_max", "MMP_max", "thickness_z0"], None),
    "aneurysm_mm2s": ("aneurysm_case1", "Dm=0,3.156e-3,3.156e-2,3.156e-1,3.156",
                      ["theta_min", "theta_max", "MMP_max", "thickness_z0"], "coarse"),
}


def run_study(name: str, args) -> str:
    """Run one sweep; its Markdown section (a table of the final states and its plot)."""
    scene, grid, columns, fixed = STUDIES[name]
    resolution = fixed or args.resolution
    out = Path(args.out) / name
    cmd = [sys.executable, "-m", "netdsl", "sweep", f"models/{scene}.toml", "--grid", grid,
           "--resolution", resolution, "--workers", str(args.workers), "--out", str(out),
           "--reuse", "--plot"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT)
    wall = time.perf_counter() - start
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    key = grid.split("=")[0]
    lines = [f"## {name}: {scene}, `--grid {grid}`, resolution {resolution}\n",
             f"{len(rows)} variants, {wall:.0f} s wall on {args.workers} workers "
             f"(task walls {min(float(r['wall_s']) for r in rows):.0f}–"
             f"{max(float(r['wall_s']) for r in rows):.0f} s).\n",
             "| " + " | ".join([key, *columns]) + " |", "|" + "---|" * (len(columns) + 1)]
    for r in rows:
        cells = [r[key], *(f"{float(r[c]):.4g}" if r.get(c) else "" for c in columns)]
        lines.append("| " + " | ".join(cells) + " |")
    image = Path(args.report or REPORT).resolve().parent / "img" / f"sweep_{name}.png"
    if args.report and (out / "sweep.png").exists():
        image.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "sweep.png", image)
        lines.append(f"\n![{name}](img/{image.name})")
    return "\n".join(lines)


HILL = ["--observe", "MMP", "--at-equilibrium", "--input", "TGFb=0.5", "--vary", "n_hill=1.1:1.4",
        "--vary", "ec50=0.4:0.53", "--vary", "k_hill=0.5:2", "--vary", "kd=0.5:2"]


def run_hill(args) -> str:
    """The Sobol indices of the aneurysm network's steady MMP in its Hill parameters."""
    out = Path(args.out) / "hill"
    subprocess.run([sys.executable, "-m", "netdsl", "sensitivity", "models/aneurysm.net", *HILL,
                    "--out", str(out), "--overwrite"], check=True, cwd=ROOT)
    with open(out / "indices.csv") as f:
        rows = list(csv.DictReader(f))
    lines = ["## hill: which Hill parameters control MMP at TGFb = 0.5?\n",
             f"`netdsl sensitivity models/aneurysm.net {' '.join(HILL)}` (Sobol, 1,024 base "
             "samples).\n",
             "| parameter | range | S1 (± 95 %) | ST (± 95 %) | local dMMP*/du |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['parameter']}` | {r['low']}–{r['high']} | "
                     f"{float(r['S1']):.3g} ± {float(r['S1_conf']):.2g} | "
                     f"{float(r['ST']):.3g} ± {float(r['ST_conf']):.2g} | "
                     f"{float(r['local_dY_du']):.3g} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="reference")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--studies", nargs="+", choices=[*STUDIES, "hill"],
                    default=[*STUDIES, "hill"])
    ap.add_argument("--out", default="runs/studies")
    ap.add_argument("--report", nargs="?", const=str(REPORT), metavar="FILE.md",
                    help=f"also write the tables to FILE.md (default {REPORT.relative_to(ROOT)})"
                         ", with the machine and the date")
    args = ap.parse_args()
    text = "\n\n".join(run_hill(args) if name == "hill" else run_study(name, args)
                       for name in args.studies)
    print(text)
    if args.report:
        path = Path(args.report)
        write_report(path.stem, "The paper's diffusivity studies", text,
                     folder=path.resolve().parent)
        print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
