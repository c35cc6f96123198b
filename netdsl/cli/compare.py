"""`netdsl compare RUN_A RUN_B`: field-by-field differences between two scene runs."""

from __future__ import annotations

import argparse
import sys

HELP = ("Compare two runs field by field (the finer mesh is the reference; difference quantiles "
        "vs field range).")
EXAMPLE = ("netdsl compare runs/aneurysm_case1 runs/aneurysm_case1_dolfinx --rtol 0.01 "
           "--plot diff.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_a", help="output folder of a scene run (or its fields.xdmf)")
    parser.add_argument("run_b", help="the other run")
    when = parser.add_mutually_exclusive_group()
    when.add_argument("--time", type=float, help="compare at this output time (year); "
                      "default: the final common output time")
    when.add_argument("--all-times", action="store_true", help="compare at every common time")
    parser.add_argument("--out", metavar="FILE.csv", help="write the table as CSV")
    parser.add_argument("--plot", metavar="FILE.png", help="histograms of the differences")
    parser.add_argument("--rtol", type=float, help="exit status 1 if any field's 95th-percentile "
                        "difference exceeds RTOL x its range")


def run(args: argparse.Namespace) -> int:
    """1 when ``--rtol`` is exceeded, else 0."""
    from netdsl.output.compare import (CompareError, compare_runs, failures, format_table,
                                       plot_histograms, write_csv)    # scipy.spatial: 0.7 s
    from netdsl.output.reader import read_run

    if args.rtol is not None and not args.rtol >= 0:
        raise CompareError(f"--rtol {args.rtol}: must be >= 0")
    c = compare_runs(read_run(args.run_a), read_run(args.run_b), args.time, args.all_times)
    print(format_table(c))
    if args.out:
        write_csv(c.rows, args.out)
        print(f"wrote {args.out}", file=sys.stderr)
    if args.plot:
        plot_histograms(c, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    if args.rtol is None:
        return 0
    failed = failures(c.rows, args.rtol)
    for r in failed:
        print(f"FAIL {r['field']} at t = {r['t']:g}: 95th-percentile difference {r['p95']:.3g} "
              f"> {args.rtol:g} x range {r['range']:.3g}")
    if not failed:
        print(f"all fields within --rtol {args.rtol:g} (95th percentile vs range)")
    return 1 if failed else 0
