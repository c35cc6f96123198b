"""`netdsl simulate`: a well-mixed network (.net) or a finite-element scene (.toml)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from netdsl.errors import NetdslError
from netdsl.scene.schema import parse_assignments

HELP = "Simulate a well-mixed network (.net), a scene (.toml) or a PEtab problem (.yaml)."
EXAMPLE = ("netdsl simulate models/graft.net --t-end 10 --dt 0.05 --set X=0 --set Y=0 "
           "--out run.csv --plot run.png\n  netdsl simulate models/graft_case1.toml "
           "--resolution coarse --out runs/graft1\n  netdsl simulate problem.yaml --out runs/petab")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="a .net model (well-mixed), a .toml scene or a PEtab "
                                      "problem (.yaml: writes simulations.tsv and result.yaml "
                                      "into --out)")
    parser.add_argument("--t-end", type=float, help="end time (year); .net models")
    parser.add_argument("--dt", type=float, help="output interval (year); .net models")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter, or set an input (prescribed species, X, Y, "
                             "Z, tr_sigma, J, theta); for scenes any scene key (repeatable)")
    parser.add_argument("--out", help="CSV file (.net; default: stdout) or output folder "
                        "(.toml; default: the scene's output folder, relative to the scene "
                        "file); relative to the working folder")
    parser.add_argument("--plot", nargs="?", const=True, default=None,
                        help="write plots: .net: a PNG file (default: --out with .png); "
                             "scenes: into the output folder (takes no file name)")
    parser.add_argument("--resolution",
                        help="built-in mesh level: coarse, reference, fine or 1..6")
    parser.add_argument("--backend",
                        help="finite-element backend for scenes (default: the scene's)")
    parser.add_argument("--rtol", type=float, default=None,
                        help=f"relative tolerance (well-mixed; default {RTOL:g})")
    parser.add_argument("--resume", action="store_true",
                        help="scenes: continue an interrupted run from the checkpoint in the "
                             "output folder")
    parser.add_argument("--overwrite", action="store_true",
                        help="scenes: replace an earlier simulate's results in the output "
                             "folder (removed first; a failed run's are replaced anyway)")


RTOL = 1e-8
SCENE_ONLY = {"resolution": "--resolution", "backend": "--backend", "resume": "--resume",
              "overwrite": "--overwrite"}
NET_ONLY = {"t_end": "--t-end", "dt": "--dt", "rtol": "--rtol"}


def run(args: argparse.Namespace) -> int:
    if args.model.endswith((".yaml", ".yml")):
        return _petab(args)
    scene = args.model.endswith(".toml")
    given = [flag for dest, flag in (NET_ONLY if scene else SCENE_ONLY).items()
             if getattr(args, dest) not in (None, False)]
    if given and scene:
        raise NetdslError(f"{', '.join(given)}: options of simulate MODEL.net, not of a scene; "
                          "for a scene set the time stepping with --set time.end=... "
                          "--set time.dt=... (and solver keys with --set solver....)")
    if given:
        raise NetdslError(f"{', '.join(given)}: options of simulate SCENE.toml (finite-element "
                          "runs), not of a well-mixed .net model; a .net takes --t-end, --dt, "
                          "--rtol, --set, --out and --plot")
    if scene and isinstance(args.plot, str):
        raise NetdslError(f"--plot {args.plot}: for a scene --plot takes no file name (the "
                          "plots are written into the output folder); use --plot alone, and "
                          "--out to choose the folder")
    if scene and args.resume and args.overwrite:
        raise NetdslError("--resume and --overwrite exclude each other: --resume continues the "
                          "earlier run, --overwrite removes it")
    if scene:
        return _scene(args)
    return _well_mixed(args)


def _petab(args: argparse.Namespace) -> int:
    from netdsl.calibration.petab import simulate_problem
    given = [flag for dest, flag in dict(NET_ONLY, **SCENE_ONLY, set="--set", plot="--plot")
             .items() if getattr(args, dest) not in (None, False, [])]
    if given:
        raise NetdslError(f"{', '.join(given)}: not options of simulate PROBLEM.yaml (a PEtab "
                          "problem is simulated at its nominal parameters); it takes --out "
                          "DIR only")
    if not args.out:
        raise NetdslError(f"simulate {args.model} needs --out DIR (the folder of "
                          "simulations.tsv and result.yaml)")
    result = simulate_problem(args.model, args.out)
    print(f"chi2 {result['chi2']:.10g}, llh {result['llh']:.10g}; wrote "
          f"{Path(args.out) / 'simulations.tsv'} and {Path(args.out) / 'result.yaml'}",
          file=sys.stderr)
    return 0


def scene_settings(args: argparse.Namespace) -> dict[str, str]:
    """--set, --backend and --resolution as scene settings (KEY -> TOML value text)."""
    settings = parse_assignments(args.set)
    if args.backend:
        settings["backend"] = f'"{args.backend}"'
    if args.resolution:
        settings["mesh.resolution"] = (args.resolution if args.resolution.isdigit()
                                       else f'"{args.resolution}"')
    return settings


def _scene(args: argparse.Namespace) -> int:
    from netdsl.driver import run_plan
    from netdsl.scene.plan import make_plan
    from netdsl.scene.schema import load_scene

    settings = scene_settings(args)
    scene = load_scene(args.model, settings)
    plan = make_plan(scene)
    out = args.out or str(scene.path.parent / scene["output.folder"])
    args.out = out                       # where an internal error's report goes
    report = run_plan(plan, out, plot=bool(args.plot), resume=args.resume, settings=settings,
                      describe=True, overwrite=args.overwrite)
    if not report["root"]:
        return 0
    t = report["timings_s"]
    parts = ", ".join(f"{k} {v:.2f} s" for k, v in t.items() if k != "total")
    print(f"done in {t['total']:.1f} s ({parts}); {report['newton_iterations']} Newton "
          f"iterations; outputs in {out}", file=sys.stderr)
    return 0


def _well_mixed(args: argparse.Namespace) -> int:
    from netdsl.chemistry.wellmixed import simulate_well_mixed
    from netdsl.codegen import compile_system
    from netdsl.chemistry.wellmixed import output_times
    from netdsl.formats import load_model, output_columns
    from netdsl.output.writers import check_writable_file

    if args.t_end is None or args.dt is None:
        raise NetdslError("simulate MODEL.net needs --t-end and --dt")
    output_times(args.t_end, args.dt)       # checks the grid before any work
    rtol = RTOL if args.rtol is None else args.rtol
    if not 1e-14 <= rtol < 1:
        raise NetdslError(f"--rtol {rtol:g}: must lie between 1e-14 and 1")
    if args.out:
        check_writable_file(args.out)
    if isinstance(args.plot, str):
        check_writable_file(args.plot)
    network = load_model(args.model)
    params, inputs = network.split_assignments(parse_assignments(args.set))
    system = network.to_ode_system(params).with_fixed_inputs(inputs)
    compiled = compile_system(system)
    t, c = simulate_well_mixed(compiled, np.array(system.initial, float),
                               system.input_row(inputs), np.array(system.param_values),
                               args.t_end, args.dt, rtol=rtol, atol=rtol * 1e-3)
    names, c = output_columns(network, system, c, t, system.input_row(inputs))  # + derived
    write_table(args.out, ["t"] + names, np.column_stack([t, c]))
    if args.plot:
        from netdsl.output.plots import plot_lines
        target = args.plot if isinstance(args.plot, str) else str(Path(args.out or "run.csv")
                                                                  .with_suffix(".png"))
        plot_lines(target, t, {n: c[:, i] for i, n in enumerate(names)}, "t (year)",
                   "concentration", f"{network.name}: well-mixed")
        print(f"wrote {target}", file=sys.stderr)
    return 0


def write_table(target: str | None, header: list[str], rows: np.ndarray) -> None:
    """CSV to a file (atomically) or to stdout."""
    from netdsl.output.writers import atomic_write_text, csv_text
    if target:
        atomic_write_text(target, csv_text(header, rows, number_format=".12g"))
        print(f"wrote {target}", file=sys.stderr)
    else:
        for start in range(0, max(len(rows), 1), 10000):     # a block at a time: no copy
            text = csv_text(header, rows[start:start + 10000], number_format=".12g")
            sys.stdout.write(text if start == 0 else text.split("\n", 1)[1])
