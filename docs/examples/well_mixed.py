"""The aneurysm network well-mixed: MMP over ten years at a fixed TGFb level."""

from pathlib import Path

import netdsl

MODELS = Path(__file__).resolve().parents[2] / "models"

model = netdsl.load_model(MODELS / "aneurysm.net")
print("species:", ", ".join(model.species), "| inputs:", ", ".join(model.inputs))

run = model.simulate(t_end=10, dt=0.5, inputs={"TGFb": 0.5})
for t, mmp in zip(run.t[::4], run["MMP"][::4]):
    print(f"t = {t:4.1f} year   MMP = {mmp:.4f}")

# a parameter override: with slower decay (kd = 0.5) TIMP rises towards 2 and shuts MMP off
slow = model.simulate(t_end=10, dt=0.5, inputs={"TGFb": 0.5}, params={"kd": 0.5})
print(f"MMP(10) with kd = 0.5: {slow['MMP'][-1]:.4f} (kd = 1: {run['MMP'][-1]:.4f})")

# what this example shows: MMP overshoots and settles near 1/4; slower decay shuts it off
assert run.t.shape == (21,) and abs(run["MMP"].max() - run["MMP"][8]) < 0.01
assert abs(run["MMP"][-1] - 0.2506) < 1e-3 and slow["MMP"][-1] < 0.02
