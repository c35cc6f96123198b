"""Fits of published PEtab benchmark problems with netdsl against the values their collection
reports; writes docs/reports/petab-benchmarks.md.

    .venv/bin/python benchmarks/petab_benchmarks.py --collection DIR [--problems NAME ...]
        [--starts 20 [NAME=N ...]] [--workers 2] [--optimizer fides] [--seed 0] [--repeats 5]
        [--out runs/petab-benchmarks] [--force] [--report [FILE.md]]

DIR holds problems in the layout of the Benchmark-Models-PEtab collection: DIR/NAME/ with a
PEtab v1 YAML file (NAME.yaml, problem.yaml, or v1/problem.yaml) and, beside it, the
collection's simulation table at the nominal parameters (simulatedData_NAME.tsv or
simulations.tsv, the measurement rows in the same order). Per problem: the reference
log-likelihood is petab.v1.calculate_llh of that table (the reference objective is its
negative); netdsl's objective and simulation at the nominal parameters are compared with it;
one simulation, one objective and one objective+gradient evaluation are timed (the median of
--repeats after one warm-up); then ``netdsl.calibration.optimize.fit`` runs --starts starts on
--workers Dask processes (``--starts 20 NAME=6``: 6 for problem NAME, 20 for the others).
Restartable: a problem's measurement is kept in OUT/NAME.json and reused by the same command
unless --force.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from report import ROOT, write_report

REPORT = ROOT / "docs" / "reports" / "petab-benchmarks.md"
YAMLS = ("{name}.yaml", "problem.yaml", "v1/problem.yaml")
TABLES = ("simulatedData_{name}.tsv", "simulations.tsv")
CONVERGED = 1e-3        # a start reached the best when its value is within this of it
NEAR_REFERENCE = 0.5    # ... and the reference when within this of the reference objective
TIGHT = (1e-12, 1e-14)  # rtol, atol of the re-evaluation of the best point


def problem_yaml(collection: Path, name: str) -> Path | None:
    """The PEtab YAML file of problem `name` in the collection, or None."""
    for pattern in YAMLS:
        path = collection / name / pattern.format(name=name)
        if path.is_file():
            return path
    return None


def problems_in(collection: Path) -> list[str]:
    """The names of the problems in the collection (folders with a PEtab YAML file)."""
    return sorted(p.name for p in collection.iterdir()
                  if p.is_dir() and problem_yaml(collection, p.name) is not None)


def reference_table(yaml: Path, name: str) -> Path | None:
    """The collection's simulation table beside the problem's YAML file, or None."""
    for pattern in TABLES:
        path = yaml.parent / pattern.format(name=name)
        if path.is_file():
            return path
    return None


def aligned(measurements, table_file: Path):
    """The measurement table with the simulation column of `table_file` (same rows, same
    order: observable, condition and time are checked); a ValueError naming the first row
    that differs."""
    import pandas as pd

    table = pd.read_csv(table_file, sep="\t")
    if len(table) != len(measurements):
        raise ValueError(f"{table_file.name}: {len(table)} rows, the measurement table has "
                         f"{len(measurements)}")
    for k, (a, b) in enumerate(zip(measurements.itertuples(), table.itertuples())):
        same_time = np.isclose(float(a.time), float(b.time), rtol=1e-6, atol=1e-9)
        if (a.observableId, a.simulationConditionId) != (b.observableId,
                                                         b.simulationConditionId) or not same_time:
            raise ValueError(f"{table_file.name} row {k + 2}: {b.observableId} "
                             f"{b.simulationConditionId} t={b.time} against the measurement "
                             f"{a.observableId} {a.simulationConditionId} t={a.time}")
    sim = measurements.rename(columns={"measurement": "simulation"})
    sim["simulation"] = table["simulation"].to_numpy(float)
    return sim


def reference(yaml: Path, name: str) -> dict:
    """Sizes of the problem and the reference llh and chi2 of the collection's table."""
    import petab.v1 as petab

    problem = petab.Problem.from_yaml(str(yaml))
    m = problem.measurement_df
    preeq = m.get("preequilibrationConditionId")
    facts = {"parameters": int(problem.parameter_df["estimate"].astype(int).sum()),
             "data": len(m), "conditions": int(m["simulationConditionId"].nunique()),
             "preequilibration": int(preeq.dropna().nunique()) if preeq is not None else 0}
    table = reference_table(yaml, name)
    if table is None:
        return {**facts, "reference_table": ""}
    sim = aligned(m, table)
    args = (m, sim, problem.observable_df, problem.parameter_df)
    return {**facts, "reference_table": table.name, "reference_llh": petab.calculate_llh(*args),
            "reference_chi2": petab.calculate_chi2(*args),
            "reference_simulation": sim["simulation"].tolist()}


def parse_starts(items: list[str]) -> tuple[int, dict[str, int]]:
    """--starts: a default count and NAME=N overrides; a ValueError for anything else."""
    default, per = None, {}
    for item in items:
        name, _, count = item.rpartition("=")
        if not count.isdigit() or int(count) < 1 or (item.count("=") and not name):
            raise ValueError(f"expected a count >= 1 or NAME=COUNT, got {item!r}")
        if name:
            per[name] = int(count)
        elif default is None:
            default = int(count)
        else:
            raise ValueError(f"two default counts: {default} and {item}")
    return (20 if default is None else default), per


def starts_of(args, name: str) -> int:
    """The number of starts for problem `name`."""
    return args.starts_per.get(name, args.starts)


def median_time(call, repeats: int) -> float:
    """Median wall seconds of call() over `repeats` runs, after one warm-up run."""
    call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def at_nominal(objective, ref: dict, repeats: int) -> dict:
    """netdsl at the nominal parameters: llh, chi2, the largest relative difference of its
    simulation from the collection's, and the times of a simulation, an objective and an
    objective+gradient evaluation (s)."""
    x = np.asarray(objective.estimated.nominal, float)
    llh, chi2 = objective.llh_chi2(x)
    sim = objective.simulation_table(x)["simulation"].to_numpy(float)
    got = {"llh": float(llh), "chi2": float(chi2), "f_nominal": float(objective(x))}
    if "reference_simulation" in ref:
        want = np.asarray(ref["reference_simulation"], float)
        floor = 1e-12 * max(np.max(np.abs(want)), 1e-300)
        got["sim_rel_diff"] = float(np.max(np.abs(sim - want) / np.maximum(np.abs(want), floor)))
    got["t_simulation"] = median_time(lambda: objective.simulation_table(x), repeats)
    got["t_objective"] = median_time(lambda: objective(x), repeats)
    got["t_gradient"] = median_time(lambda: objective.value_and_gradient(x), repeats)
    return got


def fitted(objective, starts: int, args, reference_objective: float | None, yaml: Path
           ) -> dict:
    """The multi-start fit: best value (also re-evaluated with TIGHT tolerances), start
    counts, evaluations, wall time, load; every start's final value and the best point
    (linear scale) for the kept measurement."""
    from netdsl.calibration.optimize import fit

    load = os.getloadavg()[0]
    result = fit(objective, starts=starts, optimizer=args.optimizer, seed=args.seed,
                 workers=args.workers, progress=True)
    fvals = np.asarray(result.fvals, float)
    tight = load_objective(yaml, rtol=TIGHT[0], atol=TIGHT[1])
    got = {"best": float(result.fval), "best_llh": float(result.llh),
           "best_tight": float(tight(np.asarray(result.x, float))),
           "converged": int(np.sum(fvals <= result.fval + CONVERGED)),
           "fevals": int(result.fevals), "fit_wall_s": float(result.wall_s),
           "failed": int(np.sum(~np.isfinite(fvals))),
           "load": max(load, os.getloadavg()[0]),
           "fvals": [float(v) for v in fvals],
           "best_x": dict(zip(result.names, (float(v) for v in result.linear)))}
    if reference_objective is not None:
        got["near_reference"] = int(np.sum(fvals <= reference_objective + NEAR_REFERENCE))
    return got


def load_objective(yaml: Path, **tolerances):
    """netdsl's objective of the PEtab problem at `yaml` (its default tolerances unless
    rtol, atol are given)."""
    from netdsl.calibration.petab import load_objective as load

    return load(yaml, **tolerances)


def measure(name: str, args) -> dict:
    """The problem's row: kept from the same command (unless --force), else measured."""
    yaml = problem_yaml(args.collection, name)
    key = {"yaml": str(yaml.resolve()), "starts": starts_of(args, name),
           "workers": args.workers, "optimizer": args.optimizer, "seed": args.seed,
           "repeats": args.repeats}
    kept = args.out / f"{name}.json"
    if not args.force and kept.exists():
        got = json.loads(kept.read_text())
        if got.get("key") == key:
            return got
    ref = reference(yaml, name)
    objective = load_objective(yaml)
    ref_objective = -ref["reference_llh"] if "reference_llh" in ref else None
    got = {"problem": name, "key": key, **ref, **at_nominal(objective, ref, args.repeats),
           **fitted(objective, key["starts"], args, ref_objective, yaml)}
    if ref_objective is not None:
        got["reference_objective"] = ref_objective
    got.pop("reference_simulation", None)
    args.out.mkdir(parents=True, exist_ok=True)
    partial = kept.with_suffix(".json.partial")
    partial.write_text(json.dumps(got, indent=1))
    partial.replace(kept)
    return got


def _cell(key: str, value) -> str:
    """Objective values with 8 digits, times, ratios and loads with 3, small differences
    with 2; a missing value as a dash."""
    if value is None or value == "":
        return "—"
    if not isinstance(value, float):
        return str(value)
    if key.startswith(("t_", "ratio", "load")) or key.endswith("_s"):
        return f"{value:.3g}"
    return f"{value:.8g}" if abs(value) >= 1e-2 or value == 0 else f"{value:.2g}"


def table(rows: list[dict], columns: dict[str, str]) -> str:
    """A Markdown table of rows, columns: key -> heading."""
    lines = ["| " + " | ".join(columns.values()) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(k, r.get(k)) for k in columns) + " |" for r in rows]
    return "\n".join(lines)


NOMINAL = {"problem": "problem", "parameters": "estimated parameters", "data": "data points",
           "conditions": "conditions", "preequilibration": "pre-equilibration conditions",
           "reference_llh": "reference llh", "llh": "netdsl llh", "d_llh": "llh difference",
           "sim_rel_diff": "simulation: max rel. difference"}
FITS = {"problem": "problem", "starts": "starts", "reference_objective": "reference objective",
        "best": "best objective", "best_tight": f"best, re-evaluated (rtol {TIGHT[0]:g})",
        "d_best": "best (re-evaluated) − reference",
        "converged": f"starts within {CONVERGED:g} of best",
        "near_reference": f"starts within {NEAR_REFERENCE:g} of reference",
        "failed": "failed starts", "fevals": "function evaluations",
        "fit_wall_s": "wall time (s)", "load": "load average"}
SPEED = {"problem": "problem", "t_simulation": "simulation (s)", "t_objective": "objective (s)",
         "t_gradient": "objective + gradient (s)", "ratio": "gradient / objective",
         "ratio_sim": "gradient / simulation"}


def derived(row: dict) -> dict:
    """The row with its differences and ratios."""
    out = dict(row, starts=row["key"]["starts"])
    if "reference_llh" in row:
        out["d_llh"] = row["llh"] - row["reference_llh"]
        out["d_best"] = row["best_tight"] - row["reference_objective"]
    out["ratio"] = row["t_gradient"] / row["t_objective"]
    out["ratio_sim"] = row["t_gradient"] / row["t_simulation"]
    return out


def sections(rows: list[dict], args) -> str:
    """The three tables and the failures."""
    good = [derived(r) for r in rows if "error" not in r]
    parts = ["## At the nominal parameters", table(good, NOMINAL),
             f"## Fits ({args.optimizer}, seed {args.seed}, {args.workers} workers)",
             table(good, FITS),
             f"## Time of one evaluation at the nominal parameters (median of "
             f"{args.repeats} after a warm-up)", table(good, SPEED)]
    failed = [r for r in rows if "error" in r]
    if failed:
        parts.append("Failed: " + "; ".join(f"{r['problem']}: {r['error']}" for r in failed)
                     + ".")
    return "\n\n".join(parts)


def preamble(rows: list[dict], args) -> str:
    """How the figures were measured and where the reference values come from."""
    refs = ", ".join(f"{r['problem']}: `{r['reference_table']}`" for r in rows
                     if r.get("reference_table"))
    return (f"Problems of the Benchmark-Models-PEtab collection (Hass et al. 2019, "
            f"Bioinformatics 35(17):3073), each a PEtab v1 problem of an ODE model whose SBML "
            f"file netdsl imports. **Reference values**: the collection's simulation table of "
            f"each problem at its nominal parameters (the published fit) — {refs or 'none'} — "
            f"evaluated with `petab.v1.calculate_llh` on the problem's measurement, observable "
            f"and parameter tables; the reference objective is minus that log-likelihood (no "
            f"problem here has priors). **netdsl** at the nominal parameters: the llh of its "
            f"objective and the largest relative difference of its simulation table from the "
            f"collection's. **Fits**: `netdsl.calibration.optimize.fit` with the nominal point "
            f"as the first start and Latin-hypercube points inside the bounds after it; the "
            f"best objective is the negative log-likelihood reached; function evaluations are "
            f"pyPESTO's count over all starts (each an objective with its gradient; with fides "
            f"the Fisher information matrix is asked for at the same points); the best point is "
            f"evaluated again with rtol {TIGHT[0]:g}, atol {TIGHT[1]:g} (the fit runs at the "
            f"objective's defaults), and that value is compared with the reference; wall time "
            f"is the whole fit (Dask start-up and the interval computation included). **Time "
            f"of one evaluation**: a simulation (`simulation_table`), an objective value and "
            f"an objective with its gradient (forward sensitivities) at the nominal point, in "
            f"this process. The machine is shared with other jobs: the load average is "
            f"given per fit; compare evaluation counts, not only times.\n\n")


def run_all(names: list[str], args) -> list[dict]:
    """Every problem's row, in order (a failure becomes a row with its error)."""
    from netdsl.errors import NetdslError

    args.out = args.out.resolve()
    rows = []
    for name in names:
        try:
            rows.append(measure(name, args))
        except (NetdslError, ValueError, OSError) as err:
            rows.append({"problem": name, "error": " ".join(str(err).split())})
        print(json.dumps({k: v for k, v in rows[-1].items() if k != "key"}),
              file=sys.stderr, flush=True)
    return rows


def _check(ap, args) -> list[str]:
    """Bad options: argparse's one line and exit 2; the problems to run."""
    if not args.collection.is_dir():
        ap.error(f"argument --collection: {args.collection} is not a folder")
    known = problems_in(args.collection)
    for name in args.problems or []:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f"; did you mean {close[0]}?" if close else \
                f" (it has: {', '.join(known) or 'no problems'})"
            ap.error(f"argument --problems: {name} is not a problem in {args.collection}{hint}")
    try:
        args.starts, args.starts_per = parse_starts(args.starts)
    except ValueError as err:
        ap.error(f"argument --starts: {err}")
    wrong = sorted(set(args.starts_per) - set(known))
    if wrong:
        ap.error(f"argument --starts: {wrong[0]} is not a problem in {args.collection}")
    if args.workers < 1 or args.repeats < 1:
        ap.error("--workers and --repeats must be at least 1")
    names = args.problems or known
    if not names:
        ap.error(f"argument --collection: no PEtab problem in {args.collection} "
                 f"(expected NAME/{' or NAME/'.join(YAMLS)})")
    return names


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--collection", type=Path, required=True,
                    help="a folder of PEtab problems in the collection's layout")
    ap.add_argument("--problems", nargs="+", metavar="NAME", help="default: all in --collection")
    ap.add_argument("--starts", nargs="+", default=["20"], metavar="N|NAME=N",
                    help="starts per problem (default 20); NAME=N for one problem")
    ap.add_argument("--workers", type=int, default=2, help="Dask worker processes (default 2)")
    ap.add_argument("--optimizer", choices=("fides", "lbfgsb"), default="fides")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=5,
                    help="timed evaluations at the nominal point (default 5)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "petab-benchmarks")
    ap.add_argument("--force", action="store_true", help="measure again what was kept")
    ap.add_argument("--report", nargs="?", const=str(REPORT), metavar="FILE.md",
                    help=f"write the tables to FILE.md (default {REPORT.relative_to(ROOT)})")
    args = ap.parse_args()
    names = _check(ap, args)
    rows = run_all(names, args)
    text = sections(rows, args)
    print(text)
    if args.report:
        path = Path(args.report)
        write_report(path.stem, "PEtab benchmark problems: fits against the collection's values",
                     preamble(rows, args) + text, folder=path.resolve().parent)
        print(f"wrote {path}", file=sys.stderr)
    if any("error" in r for r in rows):
        sys.exit(f"petab_benchmarks.py: {sum('error' in r for r in rows)} problem(s) failed: "
                 "see the 'Failed' line above")


if __name__ == "__main__":
    main()
