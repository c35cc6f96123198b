"""PEtab's noise models: the negative log-likelihood of measurements m given simulations y
and noise parameters sigma, with its derivatives (docs/theory.md, calibration).

With z the transformation (lin: z = y; log: z = ln y; log10: z = log10 y) of both y and m,
and r = (z(y) - z(m)) / sigma:

- normal:  nllh = ½ ln(2π σ² J²) + ½ r²
- laplace: nllh = ln(2 σ J) + |r|

where J = 1, m, m ln 10 (the Jacobian of the transformation at the measurement), exactly as
``petab.v1.calculate_single_llh``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TRANSFORMATIONS = ("lin", "log", "log10")
DISTRIBUTIONS = ("normal", "laplace")


@dataclass(frozen=True)
class Terms:
    """Per measurement [n]: nllh, d nllh / d y (simulation), d nllh / d sigma, and the
    weighted residual r (normal noise: chi2 = sum r²)."""

    nllh: np.ndarray
    d_simulation: np.ndarray
    d_sigma: np.ndarray
    residual: np.ndarray


def _transform(values: np.ndarray, transformation: str) -> tuple[np.ndarray, np.ndarray]:
    """(z(values), dz/dvalue) for one transformation."""
    if transformation == "lin":
        return values, np.ones_like(values)
    with np.errstate(divide="ignore", invalid="ignore"):
        if transformation == "log":
            return np.log(values), 1.0 / values
        return np.log10(values), 1.0 / (values * np.log(10.0))


def _jacobian(measurement: np.ndarray, transformation: str) -> np.ndarray:
    if transformation == "lin":
        return np.ones_like(measurement)
    return measurement * (1.0 if transformation == "log" else np.log(10.0))


def terms(simulation, measurement, sigma, transformation: str, distribution: str) -> Terms:
    """The noise-model terms of measurements [n] sharing one transformation and distribution
    (arrays of equal length; sigma > 0, log transformations need y, m > 0)."""
    y, m, s = (np.asarray(a, dtype=np.float64) for a in (simulation, measurement, sigma))
    zy, dz = _transform(y, transformation)
    zm, _ = _transform(m, transformation)
    jac = _jacobian(m, transformation)
    r = (zy - zm) / s
    if distribution == "normal":
        nllh = 0.5 * np.log(2.0 * np.pi * s ** 2 * jac ** 2) + 0.5 * r ** 2
        return Terms(nllh, r * dz / s, 1.0 / s - r ** 2 / s, r)
    if distribution == "laplace":
        sign = np.sign(r)
        nllh = np.log(2.0 * s * jac) + np.abs(r)
        return Terms(nllh, sign * dz / s, 1.0 / s - np.abs(r) / s, r)
    raise ValueError(f"noise distribution {distribution!r}: expected one of {DISTRIBUTIONS}")
