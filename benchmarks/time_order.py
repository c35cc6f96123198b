"""Time accuracy and cost of the schemes: the paper's first-order scheme at fixed steps, TR-BDF2
at fixed steps, and TR-BDF2 with error control at several time.rtol, each against a TR-BDF2
reference at a small fixed step; prints a Markdown table per scene (--report: also writes them
to docs/reports/accuracy.md with the machine and the date).

    .venv/bin/python benchmarks/time_order.py models/aneurysm_case1.toml models/graft_case2.toml \
        --resolution coarse --end 8 --every 0.5 --rtol 1e-2,1e-3,1e-4,1e-5 --report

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

from report import ROOT, write_report

REPORT = ROOT / "docs" / "reports" / "accuracy.md"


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
    ap.add_argument("scenes", nargs="+", metavar="scene")
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--end", type=float, default=8.0)
    ap.add_argument("--every", type=float, default=0.5)
    ap.add_argument("--dt", default="0.1,0.05", help="fixed steps of both schemes")
    ap.add_argument("--rtol", default="1e-2,1e-3,1e-4")
    ap.add_argument("--ref-dt", type=float, default=0.0125)
    ap.add_argument("--report", nargs="?", const=str(REPORT), metavar="FILE.md",
                    help=f"also write the tables to FILE.md (default {REPORT.relative_to(ROOT)})"
                         ", with the machine and the date")
    args = ap.parse_args()
    text = "\n\n".join(scene_table(scene, args) for scene in args.scenes)
    print(text)
    if args.report:
        path = Path(args.report)
        intro = ("Each scene's time error: 'error' is the largest over the summary's columns "
                 "of |q - q_ref| / max|q_ref| over the output times, q_ref a TR-BDF2 run at a "
                 f"fixed step of {args.ref_dt:g} year; steps are accepted (rejected); wall is "
                 "the whole run (a shared machine: compare the steps).\n\n")
        write_report(path.stem, "Accuracy of the time schemes", intro + text,
                     folder=path.resolve().parent)
        print(f"wrote {path}", file=sys.stderr)


def scene_table(scene: str, args) -> str:
    """The runs of one scene against its reference, as a Markdown section."""
    base = [f"time.end={args.end}", f"time.output_every={args.every}"]
    tmp = Path(tempfile.mkdtemp(prefix="netdsl_time_order_"))
    fixed = ["time.rtol=0"]
    ref, _, ref_wall = simulate(scene, tmp / "ref", args.resolution,
                                base + fixed + [f"time.dt={args.ref_dt}", 'time.scheme="trbdf2"'])
    rows = [("trbdf2 (reference)", f"dt {args.ref_dt:g}", 0.0, None, ref_wall)]
    for scheme in ("euler", "trbdf2"):
        for dt in args.dt.split(","):
            s, rep, wall = simulate(scene, tmp / f"{scheme}_{dt}", args.resolution,
                                    base + fixed + [f"time.dt={dt}", f'time.scheme="{scheme}"'])
            rows.append((scheme, f"dt {dt}", error(s, ref), rep.get("time_steps"), wall))
    for rtol in args.rtol.split(","):
        s, rep, wall = simulate(scene, tmp / f"rtol_{rtol}", args.resolution,
                                base + [f"time.dt={args.every}", 'time.scheme="trbdf2"',
                                        f"time.rtol={rtol}"])
        rows.append(("trbdf2", f"rtol {rtol} (steps <= {args.every:g})", error(s, ref),
                     rep.get("time_steps"), wall))
    lines = [f"## {scene}\n\nResolution {args.resolution}, t <= {args.end:g}, outputs every "
             f"{args.every:g}.\n",
             "| scheme | steps setting | error vs reference | steps (rejected) | smallest step | "
             "wall (s) |", "|---|---|---|---|---|---|"]
    for scheme, setting, err, steps, wall in rows:
        acc = f"{steps['accepted']} ({steps['rejected']})" if steps else ""
        small = f"{steps['smallest_step']:.3g}" if steps and steps.get("smallest_step") else ""
        lines.append(f"| {scheme} | {setting} | {err:.2e} | {acc} | {small} | {wall:.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
