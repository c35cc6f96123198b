"""A least-squares objective with a known optimum and Fisher information, for the fit tests:
y(t) = X(t) theta with normal noise sigma, theta = the linear values of x on their scales."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from netdsl.calibration.objective import Estimated, Objective
from netdsl.calibration.scales import linear_derivative, to_linear


class LinearObjective(Objective):
    """f(x) = sum ½ ln(2π σ²) + ½ ((X θ - m) / σ)², θ = to_linear(x, scales).

    times [k], design X [k, n], measurements m [k]; ``pids``: a folder where each evaluation
    touches a file named by its process id; ``fail_above``: +inf where x[0] is above it;
    ``raise_above``: an exception there; ``with_fisher``: whether ``fisher`` answers."""

    def __init__(self, times, design, measured, sigma, estimated_args, *, pids=None,
                 fail_above=None, raise_above=None, with_fisher=True):
        self.args = (times, design, measured, sigma, estimated_args)
        self.options = {"pids": pids, "fail_above": fail_above, "raise_above": raise_above,
                        "with_fisher": with_fisher}
        self.t, self.X, self.m = (np.asarray(a, float) for a in (times, design, measured))
        self.sigma = float(sigma)
        names, scales, lower, upper, nominal = estimated_args
        self.estimated = Estimated(tuple(names), tuple(scales), np.asarray(lower, float),
                                   np.asarray(upper, float), np.asarray(nominal, float))

    def _residual(self, x):
        theta = to_linear(x, self.estimated.scales)
        return (self.X @ theta - self.m) / self.sigma

    def value_and_gradient(self, x):
        x = np.asarray(x, float)
        if self.options["pids"] is not None:
            (Path(self.options["pids"]) / str(os.getpid())).touch()
        if self.options["raise_above"] is not None and x[0] > self.options["raise_above"]:
            raise ValueError(f"x[0] = {x[0]:.3g} is out of the model's range")
        if self.options["fail_above"] is not None and x[0] > self.options["fail_above"]:
            return np.inf, np.full(len(x), np.nan)
        r = self._residual(x)
        f = 0.5 * len(r) * np.log(2 * np.pi * self.sigma ** 2) + 0.5 * r @ r
        g = (self.X.T @ r / self.sigma) * linear_derivative(x, self.estimated.scales)
        return float(f), g

    def fisher(self, x):
        if not self.options["with_fisher"]:
            return None
        d = linear_derivative(x, self.estimated.scales)
        return (self.X * d).T @ (self.X * d) / self.sigma ** 2

    def llh_chi2(self, x):
        r = self._residual(x)
        return -self.value_and_gradient(x)[0], float(r @ r)

    def simulation_table(self, x):
        import pandas as pd

        theta = to_linear(x, self.estimated.scales)
        return pd.DataFrame({"observableId": "y", "simulationConditionId": "c0",
                             "time": self.t, "measurement": self.m,
                             "simulation": self.X @ theta})

    def __reduce__(self):
        return _rebuild, (self.args, self.options)


def _rebuild(args, options):
    return LinearObjective(*args, **options)


def straight_line(scales=("lin", "lin"), bounds=((-10, 10), (-10, 10)), nominal=(0.5, 0.5),
                  seed=1, sigma=0.1, **options) -> LinearObjective:
    """y = a + b t at 11 times in [0, 1], a = 1, b = 2, noise sigma (seeded)."""
    t = np.linspace(0.0, 1.0, 11)
    design = np.column_stack([np.ones_like(t), t])
    rng = np.random.default_rng(seed)
    measured = design @ np.array([1.0, 2.0]) + sigma * rng.standard_normal(len(t))
    lower, upper = zip(*bounds)
    return LinearObjective(t, design, measured, sigma,
                           (("a", "b"), scales, lower, upper, nominal), **options)


def analytic(objective: LinearObjective):
    """(theta*, covariance [n, n]) of the linear least-squares problem (linear values)."""
    X, m, s = objective.X, objective.m, objective.sigma
    cov = np.linalg.inv(X.T @ X) * s ** 2
    return cov @ X.T @ m / s ** 2, cov
