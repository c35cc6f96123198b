"""benchmarks/scaling.py (docs/reports/scaling.md): its dof counts, exponent fit and crossover,
and one tiny run end to end, restarted without rerunning."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from netdsl.meshes import graft_mesh, tube_mesh

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from scaling import (SCENES, Case, crossover, exponent, mpi_section, p2_dofs,  # noqa: E402
                     parse_sizes)

SCRIPT = ROOT / "benchmarks" / "scaling.py"


def p2_nodes(mesh) -> int:
    """Vertices + distinct edges of a tetrahedral mesh: the P2 nodes."""
    pairs = mesh.tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
    return mesh.num_vertices + len(np.unique(np.sort(pairs, axis=1), axis=0))


@pytest.mark.parametrize("make, divisions", [(graft_mesh, (2, 3, 4)), (tube_mesh, (1, 5, 7))])
def test_p2_dofs_counts_the_p2_nodes_of_the_builtin_meshes(make, divisions):
    assert p2_dofs(divisions) == 3 * p2_nodes(make(*divisions))


def test_the_ladders_span_ten_thousand_to_a_million_dofs():
    assert p2_dofs((10, 10, 16)) == 43_659 and p2_dofs((30, 30, 48)) == 1_082_811
    for _, ladder in SCENES.values():
        dofs = [p2_dofs(d) for d in ladder]
        assert dofs == sorted(dofs) and 1e4 <= dofs[0] < 1.2e4 and dofs[-1] >= 1e6


def test_exponent_fits_log_log_over_the_large_sizes_only():
    rows = [{"dofs": n, "total_s": 3.0 * n ** 1.5} for n in (1e5, 2e5, 4e5, 1e6)]
    rows.append({"dofs": 1e4, "total_s": 1e9})         # below fit_from: ignored
    assert exponent(rows, "total_s", 1.4e5) == pytest.approx(1.5, abs=1e-12)
    assert exponent(rows, "total_s", 5e5) is None       # one size: no fit


def test_crossover_is_the_smallest_size_where_amg_is_faster():
    rows = [{"linear": lin, "dofs": n, "total_s": t} for lin, n, t in
            [("direct", 10**4, 1.0), ("amg", 10**4, 3.0), ("direct", 10**5, 9.0),
             ("amg", 10**5, 8.0), ("direct", 3 * 10**5, 50.0), ("amg", 3 * 10**5, 20.0),
             ("amg", 10**6, 80.0)]]
    assert crossover(rows) == "`amg` is faster from 100,000 dofs on (8 s against 9 s)"
    assert "not faster" in crossover(rows[:2])


def test_sizes_are_divisions_or_a_largest_dof_count():
    assert parse_sizes(["6x6x10", "10x10x16"]) == ([(6, 6, 10), (10, 10, 16)], math.inf)
    assert parse_sizes(["1.4e5"]) == (None, 1.4e5)
    with pytest.raises(ValueError, match="got '6x6'"):
        parse_sizes(["6x6"])


def test_an_mpi_case_runs_dolfinx_under_the_launcher(tmp_path, monkeypatch):
    monkeypatch.setenv("NETDSL_MPIEXEC", "srun -n {n} --exact")
    cmd = Case("tube", (2, 10, 16), "amg", ranks=2).command(tmp_path, 0.5, "/x/netdsl")
    assert cmd[:5] == ["srun", "-n", "2", "--exact", "/x/netdsl"]
    assert cmd[-2:] == ["--backend", "dolfinx"] and "mesh.divisions=[2,10,16]" in cmd
    assert str(tmp_path / "tube" / "2x10x16" / "amg-dolfinx-2") in cmd
    serial = Case("graft", (2, 2, 3), "direct").command(tmp_path, 0.1, "/x/netdsl")
    assert serial[1:4] == ["-m", "netdsl", "simulate"] and "time.output_every=0.1" in serial


def test_strong_scaling_is_against_the_fewest_ranks():
    rows = [{"scene": "graft", "linear": "direct", "solver": s, "dofs": 43_659, "ranks": n,
             "total_s": t} for s, n, t in [("pardiso", 1, 8.0), ("mumps", 2, 5.0)]]
    last = mpi_section(rows).splitlines()[-1]
    assert last == "| graft | direct | mumps | 43,659 | 2 |  |  | 5 |  |  |  |  | 1.6 | 0.8 |"


def test_a_bad_option_is_one_line_and_exit_2():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--linear", "direct,lu"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.splitlines()[-1].endswith(
        "argument --linear: lu is not one of auto, direct, amg")


@pytest.mark.slow
def test_a_tiny_run_writes_the_report_and_restarts_without_rerunning(tmp_path):
    """Graft at 2x2x3 hexahedra (525 dofs) to 0.1 year, direct and amg; then again."""
    argv = [sys.executable, str(SCRIPT), "--scenes", "graft", "--sizes", "2x2x3", "3x3x4",
            "--end", "0.1", "--fit-from", "100", "--out", str(tmp_path / "runs"),
            "--report", str(tmp_path / "scaling.md")]
    subprocess.run(argv, check=True, capture_output=True, timeout=300)
    text = (tmp_path / "scaling.md").read_text()
    assert "Written by `benchmarks/scaling.py`" in text and "graft: 525, 1,323" in text
    assert "A partial run: the largest size here is 1,323 dofs" in text
    lines = [ln.split(" | ") for ln in text.splitlines() if "| 2x2x3 |" in ln]
    assert [ln[0] for ln in lines] == ["| amg", "| direct"]
    assert lines[0][1] == "amg-cg" and lines[1][1] in ("pardiso", "superlu")
    kept = tmp_path / "runs" / "graft" / "2x2x3" / "amg-skfem.json"
    measured = json.loads(kept.read_text())
    assert measured["peak_rss_MB"] > 50 and measured["command"][0] == "simulate"
    stamp = kept.stat().st_mtime_ns
    subprocess.run(argv, check=True, capture_output=True, timeout=300)
    assert kept.stat().st_mtime_ns == stamp          # kept, not rerun
