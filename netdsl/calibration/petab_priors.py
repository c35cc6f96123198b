"""PEtab's objective priors (``objectivePriorType``, ``objectivePriorParameters``) as the
negative log-density of each estimated parameter, with its gradient and Gauss-Newton term.

uniform, normal, laplace, logNormal and logLaplace are densities of the linear value;
parameterScaleUniform, parameterScaleNormal and parameterScaleLaplace of the value on the
parameter's scale. A parameter without a prior type adds nothing. The densities are not
truncated at the bounds.
"""

from __future__ import annotations

import numpy as np

from netdsl.calibration.scales import linear_derivative, to_linear
from netdsl.errors import ModelError

KINDS = ("uniform", "normal", "laplace", "logNormal", "logLaplace", "parameterScaleUniform",
         "parameterScaleNormal", "parameterScaleLaplace")


def _term(kind: str, a: float, b: float, v: float) -> tuple[float, float, float]:
    """(-log density, its derivative in v, the Gauss-Newton term in v) of one prior."""
    base = kind.replace("parameterScale", "").lower()
    if base == "uniform":
        return float(np.log(b - a)), 0.0, 0.0
    if base == "normal":
        return 0.5 * np.log(2 * np.pi * b * b) + 0.5 * ((v - a) / b) ** 2, (v - a) / b ** 2, \
            1.0 / b ** 2
    if base == "laplace":
        return np.log(2 * b) + abs(v - a) / b, np.sign(v - a) / b, 0.0
    if v <= 0:
        return np.inf, np.nan, 0.0
    u = np.log(v)
    if base == "lognormal":
        return (u + 0.5 * np.log(2 * np.pi * b * b) + 0.5 * ((u - a) / b) ** 2,
                (1.0 + (u - a) / b ** 2) / v, 1.0 / (b * v) ** 2)
    return np.log(2 * b * v) + abs(u - a) / b, (1.0 + np.sign(u - a) / b) / v, 0.0


class Priors:
    """The priors of the estimated parameters (names, scales: as ``Estimated``) read from the
    parameter table; calling it at x [n] (on scale) gives (value, gradient [n], FIM [n, n])."""

    def __init__(self, parameter_df, names, scales, file: str):
        self.scales = tuple(scales)
        self.items = []
        for k, pid in enumerate(names):
            row = parameter_df.loc[pid]
            kind = row.get("objectivePriorType", np.nan)
            if not isinstance(kind, str) or not kind:
                continue
            if kind not in KINDS:
                raise ModelError(f"parameter '{pid}': objectivePriorType '{kind}' is not one "
                                 f"of {', '.join(KINDS)}", file=file)
            numbers = [float(v) for v in str(row.get("objectivePriorParameters", "")).split(";")
                       if v.strip()]
            if len(numbers) != 2:
                raise ModelError(f"parameter '{pid}': objectivePriorParameters must be two "
                                 "numbers a;b", file=file)
            self.items.append((k, kind, *numbers))

    def __call__(self, x) -> tuple[float, np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        lin, dlin = to_linear(x, self.scales), linear_derivative(x, self.scales)
        value, grad, fim = 0.0, np.zeros(x.size), np.zeros((x.size, x.size))
        for k, kind, a, b in self.items:
            on_scale = kind.startswith("parameterScale")
            f, d, h = _term(kind, a, b, x[k] if on_scale else lin[k])
            chain = 1.0 if on_scale else dlin[k]
            value += f
            grad[k] += d * chain
            fim[k, k] += h * chain ** 2
        return value, grad, fim
