"""Parameter scales of PEtab (``parameterScale``): a value v on the linear scale is
x = v, ln v or log10 v on its scale."""

from __future__ import annotations

import numpy as np

SCALES = ("lin", "log", "log10")


def to_linear(x, scales) -> np.ndarray:
    """Linear values [n] of x [n] given on ``scales`` (one name of SCALES per entry)."""
    x = np.asarray(x, dtype=np.float64)
    return np.array([_unscale(v, s) for v, s in zip(x, scales)], dtype=np.float64)


def to_scale(v, scales) -> np.ndarray:
    """Values [n] on ``scales`` of the linear values v [n] (log scales need v > 0)."""
    v = np.asarray(v, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.array([v_ if s == "lin" else (np.log(v_) if s == "log" else np.log10(v_))
                         for v_, s in zip(v, scales)], dtype=np.float64)


def linear_derivative(x, scales) -> np.ndarray:
    """d v / d x [n]: the factor that turns a gradient in linear values into one on scale."""
    v = to_linear(x, scales)
    factor = {"lin": 1.0, "log": 1.0, "log10": np.log(10.0)}
    return np.array([1.0 if s == "lin" else factor[s] * v_ for v_, s in zip(v, scales)])


def _unscale(x: float, scale: str) -> float:
    if scale == "lin":
        return float(x)
    return float(np.exp(x)) if scale == "log" else float(10.0 ** x)
