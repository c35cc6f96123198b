"""`netdsl sensitivity MODEL`: global sensitivity indices (SALib) of a network or a scene."""

from __future__ import annotations

import argparse
import sys

from netdsl.cli.sweep import add_executor_arguments, add_folder_arguments
from netdsl.errors import NetdslError
from netdsl.scene.schema import parse_assignments

HELP = ("Global sensitivity (SALib: Sobol, Morris, FAST) of a species of a network at "
        "equilibrium or at a time, or of a scene's summary column; indices.csv (indices.png "
        "with --plot).")
EXAMPLE = ("netdsl sensitivity models/aneurysm.net --observe MMP --at-equilibrium "
           "--vary kd=0.5:2 --vary c_max=0.3:0.7 --out runs/sa --plot\n"
           "  netdsl sensitivity models/aneurysm_case1.toml --observe theta_max@8 "
           "--vary Dm=0:1e-3 --samples 16 --workers 8 --out runs/sa_scene")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="a .net network or a .toml scene")
    parser.add_argument("--observe", required=True, metavar="SPECIES|COLUMN@TIME",
                        help="network: a solved species; scene: a summary.csv column at an "
                             "output time, e.g. theta_max@8 (no @: the final time)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--at-equilibrium", action="store_true",
                      help="network: the steady state (Newton, vectorized over the samples)")
    mode.add_argument("--t-end", type=float, metavar="T",
                      help="network: the well-mixed state at time T (year)")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=LOW:HIGH",
                        help="a parameter (also one used as a Hill default or rule option) or "
                             "an input (prescribed species, X, Y, Z, t, tr_sigma, J, theta); "
                             "for scenes a numeric scene key or model parameter (repeatable)")
    parser.add_argument("--input", action="append", default=[], metavar="NAME=VALUE",
                        help="network: hold an input at a value (repeatable)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter (network) or a scene key (repeatable)")
    parser.add_argument("--method", default="sobol", choices=["sobol", "morris", "fast"],
                        help="SALib method (default sobol: S1, ST and S2 with confidence "
                             "intervals)")
    parser.add_argument("--samples", type=int, metavar="N",
                        help="base samples: Sobol N (2d + 2) evaluations (N a power of 2), "
                             "Morris N (d + 1), FAST N d (default 1024 for networks, 32 for "
                             "scenes)")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    parser.add_argument("--resolution",
                        help="scenes: built-in mesh level of every sample")
    add_folder_arguments(parser, "sensitivity", keep=None, plots="indices.png",
                         note="; required for a network")
    add_executor_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from netdsl.cli.sweep import base_settings
    from netdsl.executor import Executor
    from netdsl.sensitivity import parse_vary, run_sensitivity
    from netdsl.sweep import default_out

    vary = parse_vary(args.vary)
    scene = args.model.endswith(".toml")
    if scene:
        if args.input:
            raise NetdslError("--input is for networks; on a scene use --set")
        settings = base_settings(args)
        args.out = args.out or str(default_out(args.model, settings, "sensitivity"))
    else:
        if args.out is None:
            raise NetdslError("sensitivity MODEL.net needs --out DIR (only a scene has a "
                              "default: its output folder + '_sensitivity')")
        if args.resolution:
            raise NetdslError("--resolution is for scenes")
        if not args.at_equilibrium and args.t_end is None:
            raise NetdslError("sensitivity MODEL.net needs --at-equilibrium or --t-end T")
        settings = {**parse_assignments(args.set), **parse_assignments(args.input, "--input")}
    # a network's chunks go to Dask with --workers/--scheduler (or when many: see
    # netdsl.sensitivity.DASK_AFTER_S); a scene's samples always do
    executor = Executor(workers=args.workers, scheduler=args.scheduler,
                        timeout=args.scheduler_timeout) \
        if scene or args.workers is not None or args.scheduler else None
    try:
        if args.scheduler:
            executor.start()      # an unreachable scheduler is the first and only message
        analysis, rows = run_sensitivity(
            args.model, args.observe, vary, args.out, method=args.method, samples=args.samples,
            at_equilibrium=args.at_equilibrium, t_end=args.t_end, settings=settings,
            seed=args.seed, executor=executor, overwrite=args.overwrite, plot=args.plot)
    finally:
        if executor is not None:
            executor.close()
    cols = ["S1", "ST"] if args.method != "morris" else ["mu_star", "sigma"]
    print(f"{len(analysis.Y)} evaluations; {args.method} indices of {args.observe}:")
    print("  parameter      " + "".join(f"{c:>12}" for c in cols) + f"{'local dY/du':>14}")
    for r in rows:            # parameter, low, high, nominal, index, conf, index, conf, ...
        print(f"  {r[0]:<14} " + "".join(f"{v:12.4g}" for v in (r[4], r[6]))
              + f"{r[-2]:14.4g}")
    print(f"wrote {args.out}/indices.csv, samples.csv" + (", indices.png" if args.plot
                                                          else ""), file=sys.stderr)
    return 0
