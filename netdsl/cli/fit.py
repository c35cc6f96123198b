"""`netdsl fit PROBLEM`: multi-start fit of a PEtab problem (.yaml) or a scene calibration
(.toml) to its measurements, starts on Dask, optional profile likelihoods."""

from __future__ import annotations

import argparse
import sys

from netdsl.cli.sweep import add_executor_arguments
from netdsl.errors import NetdslError

HELP = ("Fit a PEtab problem (.yaml) or a scene calibration (.toml) to its data: multi-start "
        "local optimisation (fides or L-BFGS-B) with the starts on Dask, Wald or profile "
        "intervals; parameters.tsv, starts.tsv, result.yaml and plots in --out.")
EXAMPLE = ("netdsl fit problem.yaml --out fit --starts 20 --profile\n"
           "  netdsl fit problem.yaml --out fit --optimizer lbfgsb --seed 3 --workers 4")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("problem", help="a PEtab problem (.yaml, .yml) or a scene calibration "
                        "(.toml)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an earlier fit's results in --out (removed first)")
    parser.add_argument("--starts", type=int, default=20, metavar="N",
                        help="local optimisations: the nominal point, then Latin-hypercube "
                             "points inside the bounds (default 20)")
    parser.add_argument("--optimizer", default="fides", choices=["fides", "lbfgsb"],
                        help="local optimiser: fides (trust region, Fisher information as "
                             "Hessian where the problem gives it) or lbfgsb (default fides)")
    parser.add_argument("--rtol", type=float, default=None, metavar="R",
                        help="PEtab problems: relative tolerance of the integrators (default "
                             "1e-8; tighter for models whose fit is tolerance-sensitive)")
    parser.add_argument("--atol", type=float, default=None, metavar="A",
                        help="PEtab problems: absolute tolerance (default 1e-10)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the Latin-hypercube start points (default 0)")
    parser.add_argument("--profile", action="store_true",
                        help="profile likelihoods and their 95 %% intervals (profiles.png); "
                             "else Wald intervals from the Fisher information")
    add_executor_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from netdsl.api import load_objective
    from netdsl.calibration.optimize import check_options, fit
    from netdsl.calibration.report import check_out
    from netdsl.executor import Executor

    if not args.problem.endswith((".yaml", ".yml", ".toml")):
        raise NetdslError(f"{args.problem}: not a calibration problem (hint: give a PEtab "
                          "problem .yaml/.yml or a scene calibration .toml; a .net model is "
                          "fitted through a PEtab problem that names it)")
    check_options(args.starts, args.optimizer, args.seed)
    check_out(args.out, args.overwrite)     # before the problem is read and compiled
    executor = Executor(workers=args.workers, scheduler=args.scheduler,
                        timeout=args.scheduler_timeout)
    try:
        if args.scheduler:
            executor.start()      # an unreachable scheduler is the first and only message
        with load_objective(args.problem, workers=args.workers, scheduler=args.scheduler,
                            rtol=args.rtol, atol=args.atol) as objective:
            fitted = fit(objective, starts=args.starts, optimizer=args.optimizer,
                         seed=args.seed, profile=args.profile, out=args.out,
                         overwrite=args.overwrite, executor=executor)
    finally:
        executor.close()
    _print_summary(fitted, args.out)
    return 0


def _print_summary(fitted, out: str) -> None:
    failed = sum(not s["ok"] for s in fitted.starts)
    print(f"best of {len(fitted.starts)} starts ({failed} failed): fval {fitted.fval:.6g}, "
          f"llh {fitted.llh:.6g}, chi2 {fitted.chi2:.6g}; {fitted.fevals} evaluations, "
          f"{fitted.wall_s:.1f} s")
    print(f"  {'parameter':<16}{'scale':<7}{'value':>12}{'lower':>12}{'upper':>12}"
          f"  ({fitted.interval_method}, {fitted.confidence:.0%})")
    for name, scale, value in zip(fitted.names, fitted.scales, fitted.linear):
        low, high = fitted.intervals.get(name, (float("nan"), float("nan")))
        print(f"  {name:<16}{scale:<7}{value:12.5g}{low:12.5g}{high:12.5g}")
    print(f"wrote {out}/parameters.tsv, starts.tsv, result.yaml and plots", file=sys.stderr)
