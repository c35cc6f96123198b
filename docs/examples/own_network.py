"""A network written as a string: A and B are supplied, bind reversibly to C, and decay."""

import numpy as np

import netdsl

model = netdsl.load_model("""
species A, B [init = 0.5], C
param kf = 2
param kr = 0.5
param q = 1       # supply of A
param kd = 0.2    # decay of everything
-> A @ q
-> B @ 0.5
A + B <-> C @ kf, kr
A -> @ kd
B -> @ kd
C -> @ kd
""", name="binding")
print(model)

run = model.simulate(t_end=20, dt=1)
print("C(t) every 5 years:", np.round(run["C"][::5], 4))

# steady states as the supply of A varies
eq = model.equilibrium("q", [0.5, 1.0, 2.0])
for q, c, stable in zip(eq.values, eq["C"], eq.stable):
    print(f"q = {q:.1f}: C* = {c:.4f} ({'stable' if stable else 'unstable'})")

# what this example shows: C rises towards its steady state, which grows with the supply q
assert model.species == ("A", "B", "C") and run["C"].shape == (21,)
assert abs(run["C"][-1] - 2.1819) < 1e-3 and run["C"][-1] < eq["C"][1]
assert abs(eq["C"][1] - 2.2204) < 1e-3 and (np.diff(eq["C"]) > 0).all() and eq.stable.all()
