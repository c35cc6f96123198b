"""The paper's mesh-convergence study: graft and tube levels 1..6, unbiased and biased.

    .venv/bin/python benchmarks/convergence.py [--quick] [--levels 1 2 ...] [--workers N]
        [--out DIR] [--cases ...] [--reuse]

Cases: graft_case1 (one-way) and graft_case2 (two-way) on graft levels 1..6 (120 ... 32,400
tets), aneurysm_case1 (one-way) and aneurysm_case2 (two-way) on tube levels 1..6 (450 ... 52,500
tets), each with bias none and center, at the scenes' own time step and span (10 and 8 years,
dt = 0.05 year). Each case is a `netdsl.study` run into DIR/<case>/ (study.csv, study.md,
error_vs_time.png); the tables are printed. Errors are against the finest level of the same
bias. The full run takes hours on two cores; `--quick` (levels 1..3, 1 year, dt = 0.25 year,
a single output) is a smoke run of a few minutes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from netdsl.study import run_study

MODELS = Path(__file__).resolve().parents[1] / "models"
CASES = ("graft_case1", "graft_case2", "aneurysm_case1", "aneurysm_case2")
QUICK = {"time.end": "1.0", "time.dt": "0.25", "time.output_every": "1.0"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="levels 1..3, 1 year (smoke run)")
    parser.add_argument("--workers", type=int, default=1, help="variants run at once")
    parser.add_argument("--out", default="runs/convergence", help="output folder")
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    parser.add_argument("--levels", nargs="+", type=int, choices=range(1, 7),
                        help="mesh levels (default 1..6, --quick 1..3); errors are against "
                             "the finest one given")
    parser.add_argument("--reuse", action="store_true",
                        help="keep variants already finished in --out (e.g. add level 6)")
    args = parser.parse_args(argv)
    levels = sorted(args.levels or ([1, 2, 3] if args.quick else [1, 2, 3, 4, 5, 6]))
    settings = QUICK if args.quick else {}
    failed = 0
    for case in args.cases:
        start = time.perf_counter()
        print(f"== {case}: levels {levels[0]}..{levels[-1]}, bias none and center",
              file=sys.stderr)
        study = run_study(MODELS / f"{case}.toml", levels=levels, biases=["none", "center"],
                          workers=args.workers, out=Path(args.out) / case, settings=settings,
                          reuse=args.reuse)
        failed += sum(r["status"] != "ok" for r in study.rows)
        print((Path(args.out) / case / "study.md").read_text())
        print(f"({case}: {time.perf_counter() - start:.0f} s)\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
