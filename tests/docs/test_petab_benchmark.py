"""benchmarks/petab_benchmarks.py (docs/reports/petab-benchmarks.md) on a tiny collection of
our own: a decay A -> B observed on two conditions, with the exact solution as the
collection's simulation table; its reference values, its checks of the options, and one run
end to end, restarted without measuring again."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tests.formats.conftest import antimony_sbml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from petab_benchmarks import aligned, problem_yaml, problems_in, reference  # noqa: E402

SCRIPT = ROOT / "benchmarks" / "petab_benchmarks.py"
DECAY = """
model decay
  compartment cell = 1;
  species A in cell = 2, B in cell = 0;
  k = 0.5;
  R1: A -> B; cell*k*A;
end
"""
K, SIGMA, TIMES = 0.5, 0.05, (0.5, 1.0, 2.0, 3.0)
NOISE = (0.02, -0.03, 0.01, -0.01)


def _tsv(path: Path, rows: list[list]) -> None:
    path.write_text("".join("\t".join(str(v) for v in row) + "\n" for row in rows))


def write_collection(root: Path, name: str = "Decay_Test2026") -> Path:
    """root/name/: a PEtab v1 problem (k estimated on log10, A0 set per condition) and the
    exact simulation at the nominal k as simulatedData_name.tsv."""
    folder = root / name
    folder.mkdir(parents=True)
    (folder / "model.xml").write_text(antimony_sbml(DECAY))
    _tsv(folder / "conditions.tsv", [["conditionId", "A"], ["low", 1.0], ["high", 2.0]])
    _tsv(folder / "observables.tsv", [
        ["observableId", "observableFormula", "noiseFormula", "observableTransformation",
         "noiseDistribution"], ["obs_A", "A", "sigma", "lin", "normal"]])
    _tsv(folder / "parameters.tsv", [
        ["parameterId", "parameterScale", "lowerBound", "upperBound", "nominalValue",
         "estimate"], ["k", "log10", 0.01, 100, K, 1], ["sigma", "lin", 0.01, 1, SIGMA, 0]])
    head = ["observableId", "simulationConditionId", "time"]
    meas, sim = [[*head, "measurement"]], [[*head, "simulation"]]
    for cond, a0 in (("low", 1.0), ("high", 2.0)):
        for t, e in zip(TIMES, NOISE):
            exact = a0 * math.exp(-K * t)
            meas.append(["obs_A", cond, t, exact + e])
            sim.append(["obs_A", cond, t, exact])
    _tsv(folder / "measurements.tsv", meas)
    _tsv(folder / f"simulatedData_{name}.tsv", sim)
    (folder / f"{name}.yaml").write_text(
        "format_version: 1\nparameter_file: parameters.tsv\nproblems:\n"
        "- condition_files: [conditions.tsv]\n  measurement_files: [measurements.tsv]\n"
        "  observable_files: [observables.tsv]\n  sbml_files: [model.xml]\n")
    return folder


def test_reference_llh_is_petabs_of_the_collections_table(tmp_path):
    write_collection(tmp_path)
    assert problems_in(tmp_path) == ["Decay_Test2026"]
    ref = reference(problem_yaml(tmp_path, "Decay_Test2026"), "Decay_Test2026")
    residuals = [e / SIGMA for e in NOISE] * 2
    want = -0.5 * sum(r * r for r in residuals) - 8 * math.log(math.sqrt(2 * math.pi) * SIGMA)
    assert (ref["parameters"], ref["data"], ref["conditions"], ref["preequilibration"]) == \
        (1, 8, 2, 0)
    assert ref["reference_llh"] == pytest.approx(want, rel=1e-12)
    assert ref["reference_chi2"] == pytest.approx(sum(r * r for r in residuals), rel=1e-12)


def test_a_simulation_table_in_another_order_is_refused(tmp_path):
    import pandas as pd

    folder = write_collection(tmp_path)
    table = folder / "simulatedData_Decay_Test2026.tsv"
    lines = table.read_text().splitlines()
    table.write_text("\n".join([lines[0], lines[2], lines[1], *lines[3:]]) + "\n")
    with pytest.raises(ValueError, match=r"row 2: obs_A low t=1.0 against the measurement "
                                         r"obs_A low t=0.5"):
        aligned(pd.read_csv(folder / "measurements.tsv", sep="\t"), table)


def test_an_unknown_problem_is_exit_2_with_a_hint(tmp_path):
    write_collection(tmp_path)
    run = subprocess.run([sys.executable, str(SCRIPT), "--collection", str(tmp_path),
                          "--problems", "Decay_Test2062"], capture_output=True, text=True)
    assert run.returncode == 2
    assert "Decay_Test2062 is not a problem in" in run.stderr
    assert "did you mean Decay_Test2026?" in run.stderr


@pytest.mark.slow
def test_one_tiny_run_end_to_end_and_restarted(tmp_path):
    write_collection(tmp_path / "collection")
    out, report = tmp_path / "runs", tmp_path / "petab-benchmarks.md"
    cmd = [sys.executable, str(SCRIPT), "--collection", str(tmp_path / "collection"),
           "--starts", "1", "Decay_Test2026=2", "--workers", "1", "--repeats", "1", "--out", str(out),
           "--report", str(report)]
    subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    kept = json.loads((out / "Decay_Test2026.json").read_text())
    assert kept["llh"] == pytest.approx(kept["reference_llh"], abs=1e-6)
    assert kept["sim_rel_diff"] < 1e-6
    assert kept["best"] <= kept["reference_objective"] + 1e-9       # the fit is no worse
    assert kept["best_tight"] == pytest.approx(kept["best"], abs=1e-6)
    assert kept["converged"] == 2 and kept["near_reference"] == 2 and kept["fevals"] >= 2
    assert kept["t_gradient"] > 0 and kept["t_objective"] > 0
    text = report.read_text()
    assert "Written by `benchmarks/petab_benchmarks.py`" in text and "- machine: " in text
    assert "| Decay_Test2026 | 1 | 8 | 2 | 0 |" in text
    stamp = (out / "Decay_Test2026.json").stat().st_mtime_ns
    again = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    assert (out / "Decay_Test2026.json").stat().st_mtime_ns == stamp
    assert "| Decay_Test2026 |" in again.stdout


def test_starts_take_a_default_and_per_problem_counts():
    from petab_benchmarks import parse_starts

    assert parse_starts(["20"]) == (20, {})
    assert parse_starts(["Brannmark_JBC2010=6", "30"]) == (30, {"Brannmark_JBC2010": 6})
    for bad, why in [(["0"], "got '0'"), (["=5"], "got '=5'"), (["5", "6"], "two default"),
                     (["A=x"], "got 'A=x'")]:
        with pytest.raises(ValueError, match=why):
            parse_starts(bad)
