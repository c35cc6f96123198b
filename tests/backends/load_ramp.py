"""Shared by both backends' predictor tests: a follower-pressure ramp at θ = 1 solved with and
without the predictor."""

import numpy as np


def check_ramp(make, nv: int, pressures, saving: float) -> None:
    """`make(predictor)` builds a pressurized mechanics solver; the ramp through `pressures`
    must need fewer than `saving` times the Newton iterations (after its first two steps) with
    the predictor, and reach the same states (to 1e-8 of the largest displacement)."""
    runs = {}
    for predictor in (False, True):
        mech = make(predictor)
        its, us = [], []
        for p in pressures:
            its.append(mech.solve(np.ones(nv), pressure=p).iterations)
            us.append(mech.state()["u"])
        runs[predictor] = its, us
    (its_off, u_off), (its_on, u_on) = runs[False], runs[True]
    assert sum(its_on[2:]) < saving * sum(its_off[2:]), (its_on, its_off)
    for a, b in zip(u_on, u_off):
        np.testing.assert_allclose(a, b, atol=1e-8 * np.abs(b).max())
