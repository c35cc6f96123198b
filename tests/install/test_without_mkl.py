"""An install without MKL: pypardiso cannot be imported (as on aarch64 and Apple silicon,
where MKL has no wheels). A run then uses SuperLU (amg above AUTO_UNKNOWNS_SLOW), says so in
one line, and gives the PARDISO run's numbers; every imported package is declared."""

from __future__ import annotations

import ast
import csv
import json
import os
import re
import subprocess
import sys
import textwrap
from importlib.metadata import packages_distributions
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np
import pytest
from packaging.requirements import Requirement

from netdsl.mechanics import pardiso

ROOT = Path(__file__).resolve().parents[2]
NOTICE = "warning: MKL PARDISO is not available on this machine"
DEBIAN_STACK = {"dolfinx", "ufl", "basix", "mpi4py", "petsc4py"}   # scripts/setup_dolfinx.sh

# Run the CLI in this interpreter, then report what it loaded: whether PARDISO counted as
# available, and any MKL library or pypardiso module that got in by another path.
RUN = textwrap.dedent("""
    import sys
    from netdsl.cli.main import main
    from netdsl.mechanics import pardiso
    status = main(sys.argv[1:])
    with open("/proc/self/maps") as maps:
        mkl = sorted({line.split()[-1] for line in maps if "libmkl" in line})
    print("available", pardiso.available(), "mkl", mkl, "module", "pypardiso" in sys.modules)
    sys.exit(status)
""")


@pytest.fixture(scope="module")
def hidden(tmp_path_factory) -> Path:
    """A folder that, first on PYTHONPATH, hides pypardiso: its import raises ImportError."""
    folder = tmp_path_factory.mktemp("no-mkl")
    (folder / "pypardiso").mkdir()
    (folder / "pypardiso" / "__init__.py").write_text(
        'raise ImportError("pypardiso is hidden by the test: no MKL here")\n')
    return folder


def simulate(out: Path, *options: str, hide: Path | None = None):
    """(completed process, run.json, summary columns) of graft case 1 run to `out`."""
    env = dict(os.environ)
    env.pop("PYPARDISO_MKL_RT", None)
    env["PYTHONPATH"] = os.pathsep.join(str(p) for p in (hide, ROOT) if p is not None)
    proc = subprocess.run(
        [sys.executable, "-c", RUN, "simulate", str(ROOT / "models" / "graft_case1.toml"),
         "--out", str(out), *options], capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "run.json").read_text())
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    columns = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    return proc, report, columns


def assert_same_summary(a: dict, b: dict, rtol: float) -> None:
    assert a.keys() == b.keys()
    for name in a:
        scale = max(np.abs(a[name]).max(), 1e-300)
        assert np.abs(a[name] - b[name]).max() <= rtol * scale, name


def test_coarse_graft_without_pardiso_matches_pardiso(tmp_path, hidden):
    options = ("--resolution", "coarse", "--set", "time.end=2.0")
    proc, report, without = simulate(tmp_path / "superlu", *options, hide=hidden)
    assert proc.stderr.count(NOTICE) == 1
    notice = next(line for line in proc.stderr.splitlines() if NOTICE in line)
    assert "SuperLU" in notice and "30,000 unknowns" in notice
    assert proc.stdout.split("\n")[-2] == "available False mkl [] module False"
    assert report["linear_solver"]["name"] == "superlu"
    assert report["linear_solver"]["iterative"] is False

    proc, report, reference = simulate(tmp_path / "pardiso", *options)
    assert NOTICE not in proc.stderr
    assert report["linear_solver"]["name"] == ("pardiso" if pardiso.available() else "superlu")
    assert_same_summary(without, reference, 1e-6)


@pytest.mark.slow
def test_reference_graft_without_pardiso_runs_amg(tmp_path, hidden):
    """Above AUTO_UNKNOWNS_SLOW (the graft reference mesh: 43,659 unknowns) `auto` is amg."""
    options = ("--set", "time.end=0.5", "--set", "time.output_every=0.25")
    proc, report, without = simulate(tmp_path / "amg", *options, hide=hidden)
    assert proc.stderr.count(NOTICE) == 1
    assert report["linear_solver"]["name"] == "amg-cg"
    assert report["linear_solver"]["krylov_iterations"] > 0
    _, _, reference = simulate(tmp_path / "pardiso", *options)
    assert_same_summary(without, reference, 1e-6)


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _imported_modules() -> set[str]:
    """The top-level names of every module imported in netdsl/ and backends/."""
    names = set()
    for path in [*(ROOT / "netdsl").rglob("*.py"), *(ROOT / "backends").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split(".")[0])
    return names


def test_every_imported_package_is_declared():
    project = _project()
    requirements = [Requirement(r) for r in project["dependencies"]]
    requirements += [Requirement(r) for extra in project["optional-dependencies"].values()
                     for r in extra]
    declared = {_normal(r.name) for r in requirements}
    declared |= {_normal(e) for r in requirements for e in r.extras}   # dask[distributed]
    third_party = (_imported_modules() - set(sys.stdlib_module_names) - DEBIAN_STACK
                   - {"netdsl", "backends"})
    distributions = packages_distributions()
    missing = {m for m in third_party
               if not {_normal(d) for d in distributions.get(m, [m])} & declared}
    assert not missing
    assert {"psutil", "pypardiso", "pyamg", "bokeh"} <= third_party


@pytest.mark.parametrize("machine, wanted", [("x86_64", True), ("AMD64", True),
                                             ("aarch64", False), ("arm64", False)])
def test_pypardiso_is_required_only_where_mkl_has_wheels(machine, wanted):
    requirements = [Requirement(r) for r in _project()["dependencies"]]
    mkl = [r for r in requirements if r.name in ("pypardiso", "mkl")]
    assert [r.name for r in mkl] == ["pypardiso"]
    assert mkl[0].marker.evaluate({"platform_machine": machine}) is wanted
