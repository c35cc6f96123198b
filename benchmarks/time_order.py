"""Time accuracy and cost of the schemes: the paper's first-order scheme at fixed steps, TR-BDF2
at fixed steps, and TR-BDF2 with error control at several time.rtol, each against a TR-BDF2
reference at a small fixed step; prints a Markdown table.

    .venv/bin/python benchmarks/time_order.py models/aneurysm_case1.toml --resolution coarse \
        --end 8 --every 0.5 --rtol 1e-2,1e-3,1e-4

'error' is the largest over the summary's columns (times and QoIs) of |q - q_ref| / max|q_ref|
over time; 'steps' are accepted (rejected) steps from run.json; wall is the whole run.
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def simulate(scene, out, resolution, settings):
    cmd = [sys.executable, "-m", "netdsl", "simulate", scene, "--out", str(out),
           "--resolution", resolution]
    for s in settings:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    summary = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    report = json.loads((out / "run.json").read_text())
    return summary, report, wall


def error(s, ref):
    return max(float(np.max(np.abs(s[k] - ref[k])) / max(np.max(np.abs(ref[k])), 1e-300))
               for k in ref if k != "t")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--end", type=float, default=8.0)
    ap.add_argument("--every", type=float, default=0.5)
    ap.add_argument("--dt", default="0.1,0.05", help="fixed steps of both schemes")
    ap.add_argument("--rtol", default="1e-2,1e-3,1e-4")
    ap.add_argument("--ref-dt", type=float, default=0.0125)
    args = ap.parse_args()
    base = [f"time.end={args.end}", f"time.output_every={args.every}"]
    tmp = Path(tempfile.mkdtemp(prefix="netdsl_time_order_"))
    ref, _, ref_wall = simulate(args.scene, tmp / "ref", args.resolution,
                                base + [f"time.dt={args.ref_dt}", 'time.scheme="trbdf2"'])
    rows = [("trbdf2 (reference)", f"dt {args.ref_dt:g}", 0.0, None, ref_wall)]
    for scheme in ("euler", "trbdf2"):
        for dt in args.dt.split(","):
            s, rep, wall = simulate(args.scene, tmp / f"{scheme}_{dt}", args.resolution,
                                    base + [f"time.dt={dt}", f'time.scheme="{scheme}"'])
            rows.append((scheme, f"dt {dt}", error(s, ref), rep.get("time_steps"), wall))
    for rtol in args.rtol.split(","):
        s, rep, wall = simulate(args.scene, tmp / f"rtol_{rtol}", args.resolution,
                                base + [f"time.dt={args.every}", 'time.scheme="trbdf2"',
                                        f"time.rtol={rtol}"])
        rows.append(("trbdf2", f"rtol {rtol} (steps <= {args.every:g})", error(s, ref),
                     rep.get("time_steps"), wall))
    print(f"{args.scene}, resolution {args.resolution}, t <= {args.end:g}, outputs every "
          f"{args.every:g}\n")
    print("| scheme | steps setting | error vs reference | steps (rejected) | smallest step | "
          "wall (s) |\n|---|---|---|---|---|---|")
    for scheme, setting, err, steps, wall in rows:
        acc = f"{steps['accepted']} ({steps['rejected']})" if steps else ""
        small = f"{steps['smallest_step']:.3g}" if steps and steps.get("smallest_step") else ""
        print(f"| {scheme} | {setting} | {err:.2e} | {acc} | {small} | {wall:.1f} |")


if __name__ == "__main__":
    main()
