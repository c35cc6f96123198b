"""The paper's seven cases on the default backend: wall time, memory, Newton iterations, where
time goes, and the headline results. Each case runs in its own process (peak RSS is its own).

    .venv/bin/python benchmarks/paper_cases.py [--resolution reference] [--cases graft_case1 ...]
        [--backend skfem] [--scheme paper trbdf2] [--repeat N] [--out runs/bench] [--report]

`--scheme paper` runs the scenes as written (the paper's first-order scheme, Δt = 0.05 year);
`--scheme trbdf2` sets `time.scheme = "trbdf2"` and `time.rtol = 1e-3` only: second-order
TR-BDF2 with error control (the scene's Δt the first step, the output interval the largest);
`--scheme paper trbdf2` gives both tables. Each row also gives the process's CPU time (user +
system) and the load average when it ended, since this machine may be shared.

A coarse run of the first case warms the disk caches first (not reported).

`--report` also writes the tables to docs/reports/performance.md, with the machine and the date.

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

from report import ROOT, write_report

REPORT = ROOT / "docs" / "reports" / "performance.md"

#: --set options of each scheme: the scenes as written, or error-controlled TR-BDF2
SCHEMES = {"paper": [], "trbdf2": ["--set", 'time.scheme="trbdf2"', "--set", "time.rtol=1e-3"]}
SCHEME_TITLES = {"paper": "The scenes as written (the paper's scheme)",
                 "trbdf2": "`time.rtol = 1e-3` (TR-BDF2 with error control)"}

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
    ap.add_argument("--scheme", nargs="+", choices=SCHEMES, default=["paper"],
                    help="one table per scheme (default: paper)")
    ap.add_argument("--out", default="runs/bench")
    ap.add_argument("--no-plan-saving", action="store_true",
                    help="skip the one-way per-step vs planned comparison")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds over the cases, interleaved (a slow minute of a shared "
                         "machine then falls on every case); wall_s is then the median and "
                         "wall_min, wall_max the range")
    ap.add_argument("--report", nargs="?", const=str(REPORT), metavar="FILE.md",
                    help=f"also write the tables to FILE.md (default {REPORT.relative_to(ROOT)})"
                         ", with the machine and the date")
    args = ap.parse_args()
    if not args.cases:
        ap.error("argument --cases: name at least one case")
    if args.repeat < 1:
        ap.error(f"argument --repeat: must be >= 1, got {args.repeat}")
    rows, sections = measure(args)
    text = "\n\n".join(sections)
    print(text)
    if args.report:
        path = Path(args.report)
        write_report(path.stem, "Performance: the paper's seven cases", _preamble(args) + text,
                     folder=path.resolve().parent)
        print(f"wrote {path}", file=sys.stderr)
    failed = sorted({r["case"] for r in rows if "error" in r})
    if failed:
        _fail(f"{len(failed)} case(s) failed ({', '.join(failed)}): see the error column")


def measure(args) -> tuple[list[dict], list[str]]:
    """Run the cases for each scheme (and the plan's saving); all rows and the report's
    Markdown sections."""
    rows, sections = [], []
    for name in args.scheme:
        scheme_rows, scheme_sections = measure_scheme(args, SCHEMES[name])
        rows += scheme_rows
        sections += [f"## {SCHEME_TITLES[name]}", *scheme_sections]
    if not args.no_plan_saving:
        sections += ["## The plan's saving (one-way coupling)",
                     *plan_saving(args, rows, SCHEMES[args.scheme[0]])]
    return rows, sections


def measure_scheme(args, scheme: list[str]) -> tuple[list[dict], list[str]]:
    """The cases with the --set options ``scheme``: rows and Markdown sections."""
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
    sections = [table(rows)]
    walls = {r["case"]: r["wall_s"] for r in rows if "error" not in r}
    ratios = [f"{two} / {one} {walls[two] / walls[one]:.2f}" for two, one in SIBLINGS.items()
              if two in walls and one in walls]
    if ratios:
        sections.append("Two-way / one-way sibling, wall time: " + ", ".join(ratios) + ".")
    return rows, sections


def plan_saving(args, rows: list[dict], scheme: list[str]) -> list[str]:
    """Graft case 1 with the mechanics at every step against the plan (at outputs only), both
    with the --set options ``scheme``."""
    planned = next((r for r in rows if r["case"] == "graft_case1"), None) or \
        run_case("graft_case1", Path(args.out) / "graft_case1", args.resolution,
                 args.backend, scheme)
    per_step = run_case("graft_case1", Path(args.out) / "graft_case1_per_step",
                        args.resolution, args.backend,
                        [*scheme, "--set", "coupling.mechanics_every_step=true"])
    rows += [planned, per_step]
    sections = ["One-way graft case 1: planned (mechanics at output times) against per-step "
                "mechanics:",
                table([dict(planned, case="planned"), dict(per_step, case="per step")])]
    if "error" not in per_step and "error" not in planned:
        sections.append(
            f"Time ratio per-step / planned: {per_step['run_s'] / planned['run_s']:.1f}; "
            f"J_max {per_step['J_max']:.6g} against {planned['J_max']:.6g}, "
            f"theta_max {per_step['theta_max']:.6g} against {planned['theta_max']:.6g}.")
    return sections


def _preamble(args) -> str:
    rounds = (f"the median of {args.repeat} interleaved rounds (wall_min, wall_max: their range)"
              if args.repeat > 1 else "one round")
    return (f"Resolution `{args.resolution}`, backend `{args.backend}`; each case in "
            f"its own process after a coarse warm-up run; wall time of `netdsl simulate`, "
            f"{rounds}. `wall_s` is the whole process, `run_s` the run itself; steps are "
            f"accepted (and rejected) time steps; `newton` the Newton iterations; "
            f"`peak_rss_MB` the process's peak memory. On a shared machine wall times vary by "
            f"20-30 % between runs minutes apart with identical iteration counts; `cpu_s` and "
            f"the load average tell how far it was shared.\n\n")


def _fail(message: str) -> None:
    """One line on stderr and exit status 2, as for any failed netdsl run."""
    print(f"paper_cases.py: error: {message}", file=sys.stderr)
    sys.exit(2)


if __name__ == "__main__":
    main()
