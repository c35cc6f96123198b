"""`netdsl study SCENE`: a grid of variants; error against the finest run vs cost."""

from __future__ import annotations

import argparse
import sys

from netdsl.cli.sweep import add_executor_arguments
from netdsl.errors import NetdslError
from netdsl.scene.schema import parse_assignments
from netdsl.study import parse_levels, parse_list, run_study

HELP = ("Convergence study: a grid of mesh levels, biases, time steps and backends; error "
        "against the finest run vs cost.")
EXAMPLE = "netdsl study models/graft_case1.toml --mesh-levels 1..4 --dt 0.1,0.05 " \
          "--out runs/study_graft1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="the .toml scene")
    parser.add_argument("--mesh-levels", help="built-in mesh levels, e.g. 1..6 or 1,3,5 "
                        "(default: the scene's mesh)")
    parser.add_argument("--bias", help="mesh biases, e.g. none,center (default: the scene's)")
    parser.add_argument("--dt", help="time steps in year, e.g. 0.2,0.1,0.05 (default: the "
                        "scene's)")
    parser.add_argument("--backend", help="backends, e.g. skfem,dolfinx (default: the scene's)")
    parser.add_argument("--order", help="displacement element orders, e.g. 1,2 (default: the "
                        "scene's mesh.element_order)")
    parser.add_argument("--out", help="output folder (default: the scene's output + '_study')")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene key or model parameter in every variant")
    parser.add_argument("--reuse", action="store_true",
                        help="keep variants already finished in --out with unchanged "
                             "settings, scene and model files")
    add_executor_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """0 when every variant ran, 1 when some failed; usage errors raise NetdslError."""
    from netdsl.executor import Executor

    if args.workers is not None and args.workers < 1:
        raise NetdslError("--workers must be >= 1")
    biases = parse_list(args.bias, str, "--bias") if args.bias else None
    orders = parse_list(args.order, int, "--order") if args.order else None
    if orders and any(o not in (1, 2) for o in orders):
        raise NetdslError(f"--order {args.order!r}: expected 1 and/or 2")
    if biases and any(b not in ("none", "center") for b in biases):
        raise NetdslError(f"--bias {args.bias!r}: expected none and/or center")
    executor = Executor(workers=args.workers, scheduler=args.scheduler,
                        timeout=args.scheduler_timeout)
    try:
        study = run_study(
            args.scene, levels=parse_levels(args.mesh_levels) if args.mesh_levels else None,
            biases=biases, dts=parse_list(args.dt, float, "--dt") if args.dt else None,
            backends=parse_list(args.backend, str, "--backend") if args.backend else None,
            orders=orders, executor=executor, out=args.out,
            settings=parse_assignments(args.set), reuse=args.reuse)
    finally:
        executor.close()
    failed = [r for r in study.rows if r["status"] != "ok"]
    print(f"{len(study.rows) - len(failed)} of {len(study.rows)} variants ran", file=sys.stderr)
    return 1 if failed else 0
