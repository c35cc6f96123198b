"""Multi-start local optimisation of an ``Objective`` with pyPESTO (fides or L-BFGS-B),
the starts as Dask tasks (``netdsl.executor``), optional profile likelihoods, and the result
files of ``netdsl fit``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from netdsl.calibration.objective import Objective

OPTIMIZERS = ("fides", "lbfgsb")


@dataclass
class FitResult:
    """What a fit found; plain data (``netdsl.fit`` returns it).

    names, scales: the estimated parameters; x [n] the best point on scale, linear [n] the
    same on the linear scale; fval the best objective value (negative log-posterior), llh and
    chi2 at x; fvals [starts] the final value of every start, ascending (the waterfall);
    fevals the objective evaluations over all starts; wall_s the wall time (s);
    intervals: name -> (lower, upper) on the linear scale at ``confidence`` (0.95), by
    ``interval_method`` ("profile" or "fisher"), where they could be computed.
    """

    names: tuple[str, ...]
    scales: tuple[str, ...]
    x: np.ndarray
    linear: np.ndarray
    fval: float
    llh: float
    chi2: float
    fvals: np.ndarray
    fevals: int
    wall_s: float
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    interval_method: str = ""
    confidence: float = 0.95


def fit(objective: Objective, *, starts: int = 20, optimizer: str = "fides", seed: int = 0,
        workers: int | None = None, scheduler: str | None = None, profile: bool = False,
        out: str | Path | None = None, progress: bool = True) -> FitResult:
    """Fit ``objective`` by ``starts`` local optimisations from Latin-hypercube points inside
    the bounds (the nominal point first); starts run as Dask tasks on ``workers`` local
    processes or the cluster at ``scheduler`` (one after another when
    ``objective.parallel_inside``). profile adds profile likelihoods and their intervals.
    With ``out`` the tables, plots and result.yaml are written there (docs/guide/calibration.md)."""
    raise NotImplementedError("netdsl.calibration.optimize is being written")
