"""A tour of the Python API (docs/guide/python.md), run from the repository root (where models/
is): a network well-mixed and at steady state, then a scene on the coarse mesh."""

import os
import tempfile
from pathlib import Path

import numpy as np

import netdsl

os.chdir(Path(__file__).resolve().parents[2])   # the README's paths are relative to the root

model = netdsl.load_model("models/aneurysm.net")
print(model.species, model.parameters["kd"])           # ('MAPK', 'Smad', 'MMP', 'TIMP') 1.0

run = model.simulate(t_end=10, dt=0.1, inputs={"TGFb": 0.5}, params={"kd": 1.2})
print(run.t[-1], run["MMP"][-1])                      # arrays over time; run.as_dict()

eq = model.equilibrium("TGFb", np.linspace(0, 1, 101))
print(eq["MMP"].max(), eq.stable.all(), eq.sensitivity_of("MMP")[50])

out = tempfile.mkdtemp()
result = netdsl.run_scene("models/graft_case1.toml", out, resolution="coarse",
                          settings={"time.end": 0.5, "kdC": 0.3})
print(result.times, result.summary["theta_max"])      # summary.csv as {column: array}
theta = netdsl.read_run(out).field("theta", time=0.5)  # one vertex field [nv]
print(theta.min(), theta.max())

assert model.species == ("MAPK", "Smad", "MMP", "TIMP") and model.parameters["kd"] == 1.0
assert run.t[-1] == 10 and abs(run["MMP"][-1] - 0.22904) < 1e-4
assert abs(eq["MMP"].max() - 0.25022) < 1e-4 and eq.stable.all()
assert list(result.times) == [0.0, 0.5] and theta.shape == (len(result.points),)
assert abs(result.summary["theta_max"][-1] - 1.00826) < 1e-3
