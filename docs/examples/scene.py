"""Graft case 1 on the coarse mesh for one year; read the growth back from the run folder.

Usage: python scene.py [OUTPUT_FOLDER]   (default: a new temporary folder)
"""

import sys
import tempfile
from pathlib import Path

import netdsl

MODELS = Path(__file__).resolve().parents[2] / "models"
out = sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="netdsl_graft_")

run = netdsl.run_scene(MODELS / "graft_case1.toml", out, resolution="coarse",
                       settings={"time.end": 1.0})
times = ", ".join(f"{t:g}" for t in run.times)
print(f"{len(run.points)} vertices; output times (year): {times}")
for t, theta in zip(run.summary["t"], run.summary["theta_max"]):
    print(f"t = {t:.1f} year   theta_max = {theta:.5f}")
theta = run.field("theta", time=1.0)
print(f"theta at t = 1 over the vertices: {theta.min():.5f} .. {theta.max():.5f}")
print(f"Newton iterations: {run.report['newton_iterations']}; outputs in {out}")

# what this example shows: three outputs, growth of about 4 % by year 1, the files written
assert list(run.times) == [0.0, 0.5, 1.0]
assert abs(run.summary["theta_max"][-1] - 1.0433) < 2e-3
assert theta.shape == (len(run.points),) and theta.max() == run.summary["theta_max"][-1]
assert all((Path(out) / name).exists() for name in ("fields.xdmf", "summary.csv", "run.json"))
