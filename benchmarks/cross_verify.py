"""Cross-verification: every paper case on both backends, with the field differences.

Run in the environment that has both backends (scripts/setup_dolfinx.sh):

    .venv-dolfinx/bin/python benchmarks/cross_verify.py [--resolution reference] [--cases ...]
        [--ranks 1] [--out runs/cross]

For each case: wall time and peak memory of each backend (each run in its own process), and per
field (J, trsig, theta, every species) the 50th and 95th percentile of |difference| as % of the
field's range at the final time. Target: p95 < 1 %, p50 < 0.1 %.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from netdsl.compare import compare_runs, read_run

CASES = ["graft_case1", "graft_case2", "graft_case3", "graft_case4",
         "aneurysm_case1", "aneurysm_case2", "aneurysm_case3"]


def simulate(case: str, backend: str, out: Path, resolution: str, ranks: int) -> tuple[float, float]:
    """Run one case in a fresh process; (wall s, peak RSS MB of the largest child)."""
    cmd = [sys.executable, "-m", "netdsl.cli", "simulate", f"models/{case}.toml", "--backend",
           backend, "--resolution", resolution, "--out", str(out)]
    env = dict(os.environ)
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks)] + cmd
        env.update(OPENBLAS_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1",
                   OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{case} on {backend}: {proc.stderr.strip().splitlines()[-1]}")
    peak = max(before, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
    return wall, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="reference")
    ap.add_argument("--cases", nargs="*", default=CASES)
    ap.add_argument("--ranks", type=int, default=1, help="MPI ranks for the dolfinx runs")
    ap.add_argument("--out", default="runs/cross")
    args = ap.parse_args()
    print("| case | skfem s | dolfinx s | field | p50 % | p95 % | max % |")
    print("|---|---|---|---|---|---|---|")
    for case in args.cases:
        runs = {}
        for backend in ("skfem", "dolfinx"):
            out = Path(args.out) / f"{case}_{backend}"
            runs[backend] = (out, *simulate(case, backend, out, args.resolution,
                                            args.ranks if backend == "dolfinx" else 1))
        c = compare_runs(read_run(runs["dolfinx"][0]), read_run(runs["skfem"][0]))
        for k, row in enumerate(c.rows):
            times = (f"{runs['skfem'][1]:.0f} ({runs['skfem'][2]:.0f} MB)",
                     f"{runs['dolfinx'][1]:.0f} ({runs['dolfinx'][2]:.0f} MB)") if k == 0 \
                else ("", "")
            print(f"| {case if k == 0 else ''} | {times[0]} | {times[1]} | {row['field']} | "
                  f"{row['p50_pct']:.3g} | {row['p95_pct']:.3g} | {row['max_pct']:.3g} |",
                  flush=True)


if __name__ == "__main__":
    main()
