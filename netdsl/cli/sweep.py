"""`netdsl sweep SCENE`: a grid of parameter variants, one Dask task each."""

from __future__ import annotations

import argparse
import sys

from netdsl.errors import NetdslError
from netdsl.scene.schema import parse_assignments

HELP = ("Parameter sweep of a scene: the product (or --zip) of --grid lists, each variant one "
        "task on a local Dask cluster or an existing scheduler; sweep.csv (sweep.png with "
        "--plot).")
EXAMPLE = ("netdsl sweep models/graft_case1.toml --grid Dc=0,1e-5,1e-4,1e-3 "
           "--out runs/graft1_sweep --workers 4 --plot")


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """--workers N | --scheduler ADDRESS (shared by sweep, sensitivity and study)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, default=None, metavar="N",
                       help="worker processes of a local Dask cluster, one thread each "
                            "(default: the cores)")
    group.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on an existing Dask cluster: an address (tcp://host:8786) "
                            "or a scheduler file (*.json, from dask-mpi --scheduler-file)")
    parser.add_argument("--scheduler-timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait for --scheduler to answer (default 5)")


def add_folder_arguments(parser: argparse.ArgumentParser, command: str,
                         keep: tuple[str, str] | None, plots: str, note: str = "") -> None:
    """--out, --overwrite, the option that continues an earlier run (``keep``: its flag and
    help) and --plot: the same for every command that writes a folder (sweep, study,
    sensitivity; simulate SCENE has them too). ``note`` ends the --out help."""
    parser.add_argument("--out", metavar="DIR", help="output folder (default: the scene's "
                        f"output folder + '_{command}', relative to the scene file{note})")
    parser.add_argument("--overwrite", action="store_true",
                        help=f"replace an earlier {command}'s results in --out (removed first)")
    if keep is not None:
        parser.add_argument(keep[0], action="store_true", help=keep[1])
    parser.add_argument("--plot", action="store_true", help=f"write {plots} into --out")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="the .toml scene")
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                        help="a scene key or model parameter and its values (repeatable; "
                             "values as --set takes them)")
    parser.add_argument("--zip", action="store_true",
                        help="pair the --grid lists element by element instead of the product")
    parser.add_argument("--resolution",
                        help="built-in mesh level of every variant: coarse, reference, fine or "
                             "1..6")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene key or model parameter in every variant")
    add_folder_arguments(parser, "sweep", keep=("--reuse", "keep the variants already "
                         "finished in --out with unchanged settings, scene and model files; "
                         "run the others"), plots="sweep.png")
    add_executor_arguments(parser)
    parser.add_argument("--mpi", type=int, metavar="RANKS",
                        help="run each variant as `mpirun -n RANKS netdsl simulate` from its "
                             "task (DOLFINx backend; launcher from $NETDSL_MPIEXEC, default "
                             "'mpirun -n {n}')")


def base_settings(args: argparse.Namespace) -> dict[str, str]:
    settings = parse_assignments(args.set)
    if getattr(args, "resolution", None):
        settings["mesh.resolution"] = (args.resolution if args.resolution.isdigit()
                                       else f'"{args.resolution}"')
    return settings


def run(args: argparse.Namespace) -> int:
    """0 when every variant ran, 1 when some failed; usage errors raise NetdslError."""
    from netdsl.executor import Executor
    from netdsl.sweep import default_out, failed_count, parse_grid, run_sweep

    grid = parse_grid(args.grid)
    settings = base_settings(args)
    if args.reuse and args.overwrite:
        raise NetdslError("--reuse and --overwrite exclude each other: --reuse keeps the "
                          "finished variants, --overwrite removes them")
    args.out = args.out or str(default_out(args.scene, settings, "sweep"))
    executor = Executor(workers=args.workers, scheduler=args.scheduler,
                        timeout=args.scheduler_timeout)
    try:
        rows = run_sweep(args.scene, grid, args.out, zip_lists=args.zip, settings=settings,
                         executor=executor, reuse=args.reuse, overwrite=args.overwrite,
                         plot=args.plot, mpi=args.mpi)
    finally:
        executor.close()
    failed = failed_count(rows)
    print(f"{len(rows) - failed} of {len(rows)} variants ran; {args.out}/sweep.csv",
          file=sys.stderr)
    return 1 if failed else 0
