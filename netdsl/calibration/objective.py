"""The interface between a calibration problem and the optimiser.

An objective is the negative log-posterior (negative log-likelihood, plus the negative log of
the priors where a problem gives them) of the estimated parameters x [n], each on its own
scale (``netdsl.calibration.scales``). ``netdsl.calibration.optimize`` drives any objective
through this interface only: PEtab problems (``petab``) and scene calibrations (``scene``)
implement it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from netdsl.calibration.scales import to_linear


@dataclass(frozen=True)
class Estimated:
    """The estimated parameters, in the order of x: ids, scales, bounds and nominal values on
    their scales (each [n]), and the noise-model kind of the objective."""

    names: tuple[str, ...]
    scales: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    nominal: np.ndarray

    def linear(self, x) -> np.ndarray:
        """x [n] on the linear scale."""
        return to_linear(x, self.scales)


class Objective(ABC):
    """Negative log-posterior of x [n] (on scale). Subclasses set ``estimated`` and implement
    ``value_and_gradient``; pickling must rebuild the objective from its inputs (files and
    options, see ``__reduce__``) so a Dask worker compiles its own kernels."""

    estimated: Estimated
    #: True when one evaluation already runs in parallel (finite-difference gradients of
    #: finite-element runs): the optimiser then runs its starts one after another
    parallel_inside: bool = False

    def __enter__(self) -> "Objective":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop what the objective started (a Dask cluster of its own); nothing by default."""

    def __deepcopy__(self, memo) -> "Objective":
        """Itself: evaluations change nothing but caches, and pyPESTO deep-copies the problem
        of every start (a copy would reload and recompile, or start a second cluster)."""
        return self

    def __call__(self, x) -> float:
        """Value only (may be cheaper than with the gradient)."""
        return self.value_and_gradient(x)[0]

    @abstractmethod
    def value_and_gradient(self, x) -> tuple[float, np.ndarray]:
        """(value, d value / d x [n]); value is +inf where the model cannot be simulated."""

    def fisher(self, x) -> np.ndarray | None:
        """Fisher information [n, n] at x (Gauss-Newton approximation of the Hessian, on
        scale), or None where the objective cannot give one."""
        return None

    def value_gradient_fisher(self, x) -> tuple[float, np.ndarray, np.ndarray | None]:
        """(value, gradient [n], Fisher information [n, n] or None) at x; an objective that
        gets all three from one simulation overrides it (what a trust-region step needs)."""
        value, gradient = self.value_and_gradient(x)
        return value, gradient, self.fisher(x)

    def llh_chi2(self, x) -> tuple[float, float]:
        """(log-likelihood without priors, chi2 = sum of squared weighted residuals) at x."""
        raise NotImplementedError(f"{type(self).__name__} does not report llh and chi2")

    def simulation_table(self, x):
        """The measurements with the simulated value of each at x: a pandas DataFrame in
        PEtab's simulation-table form (the measurement table with a ``simulation`` column),
        keeping ``measurement`` beside it for the tables and plots of a fit."""
        raise NotImplementedError(f"{type(self).__name__} gives no simulation table")

    @abstractmethod
    def __reduce__(self):
        """(callable, args) that rebuild this objective in another process."""
