"""Compile-time scaling of netdsl on generated networks (issue 11).

Generates two families of `.net` files, compiles each in a fresh process (cold: empty cache,
then cached: same cache; each is python start-up + import netdsl + parse + to_ode_system +
compile_system + warmup, i.e. numba compile or cache load of every kernel) and prints a table
of wall and CPU time (the machine may be shared: CPU time is the steadier figure), the split
of the cold time (parse, to_ode_system, compile + warmup), peak memory (max RSS of the child
process), plus the exponent b of a least-squares fit time ~ a * size^b over the chain sizes.

- ``chain N``: a chain of N species with 3 parameters per species (about 5.1 lines per species):
  S_i <-> S_{i+1} @ kf_i, kr_i; S_i -> @ kd_i; a source into S_0. 2,000 species is the
  10,000-line network of the issue.
- ``mass N``: N species and 4 N random mass-action reactions (uni- and bimolecular, some
  reversible, 10% with a Hill-free derived rate), like a large BioNetGen network; followed by
  a well-mixed simulation to t = 1 year.

Usage: python benchmarks/compile_scaling.py [--chain 250 500 1000 2000] [--mass 10000] [--report]
(--report: also write the table to docs/reports/compile.md, with the machine and the date)
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from report import run_and_report


def chain_network(n: int) -> str:
    """A chain of n species, 3 n parameters, about 5.1 n lines."""
    lines = [f"# generated chain of {n} species", "param k_in = 1"]
    for i in range(0, n, 10):
        names = ", ".join(f"S_{j}" for j in range(i, min(n, i + 10)))
        lines.append(f"species {names} [init = 0.01]")
    for i in range(n):
        lines.append(f"param kf_{i} = {1.0 + 0.001 * i:g}")
        lines.append(f"param kr_{i} = {0.5 + 0.0005 * i:g}")
        lines.append(f"param kd_{i} = {0.1:g}")
    lines.append("-> S_0 @ k_in")
    for i in range(n):
        if i + 1 < n:
            lines.append(f"S_{i} <-> S_{i + 1} @ kf_{i}, kr_{i}")
        lines.append(f"S_{i} -> @ kd_{i}")
    return "\n".join(lines) + "\n"


def mass_action_network(n: int, per_species: int = 4, seed: int = 1) -> str:
    """n species and per_species * n random mass-action reactions (BioNetGen-like)."""
    rng = random.Random(seed)
    lines = [f"# generated mass-action network: {n} species, {per_species * n} reactions"]
    lines.append("param kb = 0.3")
    lines.append("param ku = 0.2")
    lines.append("param kd = 0.05")
    lines.append("param kk = 2 * kb")          # a derived rate
    for i in range(0, n, 10):
        names = ", ".join(f"M{j}" for j in range(i, min(n, i + 10)))
        lines.append(f"species {names} [init = 0.1]")
    lines.append("-> M0 @ ku")
    for r in range(per_species * n - 1):
        kind = rng.random()
        a = rng.randrange(n)
        b = rng.randrange(n)
        c = rng.randrange(n)
        if kind < 0.4:
            lines.append(f"M{a} + M{b} <-> M{c} @ kb, ku")
        elif kind < 0.7:
            lines.append(f"M{a} -> M{b} @ ku")
        elif kind < 0.9:
            lines.append(f"M{a} -> @ kd")
        else:
            lines.append(f"M{a} + M{b} -> M{c} + M{a} @ kk")
    return "\n".join(lines) + "\n"


CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from netdsl.formats import load_model
from netdsl.codegen import compile_system
net = load_model(sys.argv[1])
t1 = time.perf_counter()
system = net.to_ode_system()
t2 = time.perf_counter()
compiled = compile_system(system)
compiled.warmup()
t3 = time.perf_counter()
out = dict(parse=t1 - t0, ode=t2 - t1, compile=t3 - t2, total=t3 - t0, ns=compiled.ns)
if sys.argv[2] == "simulate":
    import numpy as np
    from netdsl.chemistry.wellmixed import simulate_well_mixed
    c0 = np.array(system.initial)
    row = system.input_row({})
    t, c = simulate_well_mixed(compiled, c0, row, None, 1.0, 0.5)
    out["simulate"] = time.perf_counter() - t3
    out["finite"] = bool(np.isfinite(c).all())
usage = resource.getrusage(resource.RUSAGE_SELF)
out["rss_mb"] = usage.ru_maxrss / 1024
out["cpu"] = usage.ru_utime + usage.ru_stime
print(json.dumps(out))
"""


def run_child(path: Path, cache: Path, mode: str = "compile") -> dict:
    env = dict(os.environ, NETDSL_CACHE=str(cache), NUMBA_CACHE_DIR=str(cache / "numba"))
    start = time.perf_counter()
    # the child's stderr (netdsl's progress lines) goes to ours
    proc = subprocess.run([sys.executable, "-c", CHILD, str(path), mode], env=env,
                          stdout=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{path.name}: exit {proc.returncode}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["wall"] = wall
    return result


def measure(text: str, name: str, work: Path, simulate: bool = False) -> tuple[dict, dict]:
    path = work / f"{name}.net"
    path.write_text(text)
    cache = work / f"cache_{name}"
    shutil.rmtree(cache, ignore_errors=True)
    cold = run_child(path, cache, "simulate" if simulate else "compile")
    cached = run_child(path, cache)
    return cold, cached


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chain", type=int, nargs="*", default=[250, 500, 1000, 2000])
    parser.add_argument("--mass", type=int, nargs="*", default=[10000])
    parser.add_argument("--keep", help="work directory to keep (default: a temporary one)")
    args = parser.parse_args(argv)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="netdsl_scaling_"))
    work.mkdir(parents=True, exist_ok=True)
    head = (f"{'network':<8} {'species':>7} {'lines':>6} {'cold s':>7} {'cpu s':>6} "
            f"{'(parse':>7} {'ode':>5} {'compile)':>8} {'cached s':>8} {'cpu s':>6} "
            f"{'peak MB':>7} {'sim s':>6}")
    print(head, flush=True)
    sizes, times = [], []
    rows = [("chain", n, chain_network(n), False) for n in args.chain]
    rows += [("mass", n, mass_action_network(n), True) for n in args.mass]
    for family, n, text, simulate in rows:
        cold, cached = measure(text, f"{family}{n}", work, simulate)
        if family == "chain":
            sizes.append(n)
            times.append((cold["wall"], cold["cpu"], cold["total"] - cold["parse"]))
        sim = f"{cold['simulate']:6.1f}" if "simulate" in cold else f"{'-':>6}"
        print(f"{family:<8} {n:>7} {text.count(chr(10)):>6} {cold['wall']:7.1f} "
              f"{cold['cpu']:6.1f} {cold['parse']:7.1f} {cold['ode']:5.1f} "
              f"{cold['compile']:8.1f} {cached['wall']:8.2f} {cached['cpu']:6.2f} "
              f"{max(cold['rss_mb'], cached['rss_mb']):7.0f} {sim}", flush=True)
    if len(sizes) >= 2:
        print(f"\nfitted exponent b of time ~ n^b over chain sizes {sizes} (cold):")
        for k, what in enumerate(["wall time", "CPU time", "wall time without parsing"]):
            b, _ = np.polyfit(np.log(sizes), np.log([t[k] for t in times]), 1)
            print(f"  {what:<26} b = {b:.2f}")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    run_and_report(main, "compile", "Compile time of large networks")
