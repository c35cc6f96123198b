"""A two-way step solves its end state, then again with corrected inputs (θ slightly changed):
the next step's start must still be extrapolated along the growth path, in every backend."""

import numpy as np


def check_re_solve(make, points) -> None:
    """Along a growth path solved once per step, and again with every state re-solved at a
    slightly changed θ (`revision=True`): the steps after the third need at most one more
    iteration in all (the re-solve replaces the state it revises; kept as a new path point,
    the next extrapolation had no usable last increment and Newton started from the last
    state: scikit-fem, 2×2×2 cube, 38 against 23 iterations over the last seven steps).
    `make()` gives a fresh mechanics."""
    x, y, z = np.asarray(points).T
    steps = np.linspace(0.1, 1.0, 10)
    shape = 0.3 * x + 0.4 * y * z + 0.2 * z
    runs = {}
    for re_solve in (False, True):
        mech, its = make(), []
        for s in steps:
            its.append(mech.solve(1 + s * shape).iterations)
            if re_solve:
                mech.solve(1 + s * shape + 1e-3 * (steps[1] - steps[0]) * x * y,
                           revision=True)
        runs[re_solve] = its
    assert sum(runs[True][3:]) <= sum(runs[False][3:]) + 1, runs
