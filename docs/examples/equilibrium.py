"""Steady MMP of the aneurysm network along TGFb: where it peaks, and whether it is stable."""

from pathlib import Path

import numpy as np

import netdsl

MODELS = Path(__file__).resolve().parents[2] / "models"

model = netdsl.load_model(MODELS / "aneurysm.net")
eq = model.equilibrium("TGFb", np.linspace(0, 1, 1001))

mmp = eq["MMP"]
k = int(np.argmax(mmp))
print(f"MMP* peaks at TGFb = {eq.values[k]:.3f}: MMP* = {mmp[k]:.4f}")
i = int(np.argmin(np.abs(eq.values - 0.5)))
print(f"MMP*(TGFb = 0.5) = {mmp[i]:.4f}, dMMP*/dTGFb = {eq.sensitivity_of('MMP')[i]:.4f}")
print(f"{int(eq.stable.sum())} of {eq.values.size} steady states are stable")

# what this example shows: the peak near TGFb = 0.49, MMP* = 1/4 at TGFb = 0.5, all stable
assert abs(eq.values[k] - 0.487) < 2e-3 and abs(mmp[k] - 0.2502) < 1e-4
assert abs(mmp[i] - 0.25) < 1e-4 and eq.sensitivity_of("MMP")[i] < 0
assert eq.stable.all()
