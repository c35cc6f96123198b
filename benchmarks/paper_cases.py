"""The paper's seven cases on the default backend: wall time, memory, Newton iterations, where
time goes, and the headline results. Each case runs in its own process (peak RSS is its own).

    .venv/bin/python benchmarks/paper_cases.py [--resolution reference] [--cases graft_case1 ...]
        [--backend skfem] [--scheme paper|trbdf2] [--repeat N] [--out runs/bench]

`--scheme paper` runs the scenes as written (the paper's first-order scheme, Δt = 0.05 year);
`--scheme trbdf2` adds `time.rtol = 1e-3` only, which selects second-order TR-BDF2 with error
control (the scene's Δt the first step, the output interval the largest). Each row also gives the process's CPU
time (user + system) and the load average when it ended, since this machine may be shared.

A coarse run of the first case warms the disk caches first (not reported).

Also measures the plan's saving for one-way coupling: graft case 1 solved the per-step way
(`coupling.mechanics_every_step = true`) against the planned way (mechanics at outputs only).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: each two-way case and its one-way sibling (the same network and scene without the feedback)
SIBLINGS = {"graft_case2": "graft_case1", "graft_case4": "graft_case3",
            "aneurysm_case2": "aneurysm_case1"}

CASES = ["graft_case1", "graft_case2", "graft_case3", "graft_case4",
         "aneurysm_case1", "aneurysm_case2", "aneurysm_case3"]


def run_case(scene: str, out: Path, resolution: str, backend: str, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "netdsl", "simulate", f"models/{scene}.toml", "--overwrite",
           "--out", str(out), "--resolution", resolution, "--backend", backend, *extra]
    start = time.perf_counter()
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)          # this child's own peak RSS and CPU
        wall = time.perf_counter() - start
        err.seek(0)
        stderr = err.read()
    if os.waitstatus_to_exitcode(status) != 0:
        return {"case": scene, "error": stderr.strip().splitlines()[-1]}
    rss, cpu = usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime
    report = json.loads((out / "run.json").read_text())
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    first, last = rows[0], rows[-1]
    t = report["timings_s"]
    steps = report.get("time_steps", {})
    return {"case": scene, "tets": report["tets"], "wall_s": wall, "cpu_s": cpu,
            "load": os.getloadavg()[0], "run_s": t["total"],
            "steps": steps.get("accepted"), "rejected": steps.get("rejected"),
            "mechanics_s": t.get("mechanics", 0.0), "chemistry_s": t.get("chemistry", 0.0),
            "diffusion_s": t.get("diffusion", 0.0), "output_s": t.get("output", 0.0),
            "setup_s": t.get("setup", 0.0), "newton": report["newton_iterations"],
            "peak_rss_MB": rss, "J_max": float(last["J_max"]),
            "theta_max": float(last["theta_max"]),
            "volume_ratio": float(last["volume"]) / float(first["volume"]),
            "trsig_max_abs": max(abs(float(last["trsig_min"])), abs(float(last["trsig_max"])))}


def median_row(rows: list[dict]) -> dict:
    """One case's rounds as one row: the last run's figures with wall_s the median of the
    rounds and wall_min, wall_max their range (several rounds); the first failure if any."""
    failed = [r for r in rows if "error" in r]
    if failed:
        return failed[0]
    if len(rows) == 1:
        return rows[0]
    walls = sorted(r["wall_s"] for r in rows)
    return dict(rows[-1], wall_s=float(statistics.median(walls)), wall_min=walls[0],
                wall_max=walls[-1])


def table(rows: list[dict]) -> str:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = [f"{r[k]:.4g}" if isinstance(r.get(k), float) else str(r.get(k, "")) for k in keys]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="reference")
    ap.add_argument("--cases", nargs="*", default=CASES, choices=CASES, metavar="CASE")
    ap.add_argument("--backend", default="skfem")
    ap.add_argument("--scheme", choices=("paper", "trbdf2"), default="paper")
    ap.add_argument("--out", default="runs/bench")
    ap.add_argument("--no-plan-saving", action="store_true",
                    help="skip the one-way per-step vs planned comparison")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds over the cases, interleaved (a slow minute of a shared "
                         "machine then falls on every case); wall_s is then the median and "
                         "wall_min, wall_max the range")
    args = ap.parse_args()
    if not args.cases:
        ap.error("argument --cases: name at least one case")
    if args.repeat < 1:
        ap.error(f"argument --repeat: must be >= 1, got {args.repeat}")
    scheme = [] if args.scheme == "paper" else ["--set", "time.rtol=1e-3"]
    # warm-up (not reported): the first netdsl process after a while loads its libraries and
    # numba caches from disk, 1.5-3 s that would otherwise fall on the first case
    warm = run_case(args.cases[0], Path(args.out) / "warm-up", "coarse", args.backend, scheme)
    if "error" in warm:                 # (an unwritable --out, a missing backend, ...)
        _fail(f"the coarse warm-up run of {args.cases[0]} failed: {warm['error']}")
    runs: dict[str, list[dict]] = {case: [] for case in args.cases}
    for _ in range(args.repeat):
        for case in args.cases:
            runs[case].append(run_case(case, Path(args.out) / case, args.resolution,
                                       args.backend, scheme))
            print(json.dumps(runs[case][-1]), file=sys.stderr)
    rows = [median_row(runs[case]) for case in args.cases]
    print(table(rows))
    walls = {r["case"]: r["wall_s"] for r in rows if "error" not in r}
    ratios = [f"{two} / {one} {walls[two] / walls[one]:.2f}" for two, one in SIBLINGS.items()
              if two in walls and one in walls]
    if ratios:
        print("\ntwo-way / one-way sibling, wall time: " + ", ".join(ratios))
    if not args.no_plan_saving:
        planned = next((r for r in rows if r["case"] == "graft_case1"), None) or \
            run_case("graft_case1", Path(args.out) / "graft_case1", args.resolution,
                     args.backend, [])
        per_step = run_case("graft_case1", Path(args.out) / "graft_case1_per_step",
                            args.resolution, args.backend,
                            ["--set", "coupling.mechanics_every_step=true"])
        print("\none-way graft case 1: planned (mechanics at outputs) vs per-step mechanics")
        print(table([dict(planned, case="planned"), dict(per_step, case="per step")]))
        if "error" not in per_step and "error" not in planned:
            print(f"time ratio per-step / planned: {per_step['run_s'] / planned['run_s']:.1f}; "
                  f"J_max {per_step['J_max']:.6g} vs {planned['J_max']:.6g}, "
                  f"theta_max {per_step['theta_max']:.6g} vs {planned['theta_max']:.6g}")
        rows += [planned, per_step]
    failed = sorted({r["case"] for r in rows if "error" in r})
    if failed:
        _fail(f"{len(failed)} case(s) failed ({', '.join(failed)}): see the error column")


def _fail(message: str) -> None:
    """One line on stderr and exit status 2, as for any failed netdsl run."""
    print(f"paper_cases.py: error: {message}", file=sys.stderr)
    sys.exit(2)


if __name__ == "__main__":
    main()
