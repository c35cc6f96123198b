"""Multi-start local optimisation of an ``Objective`` with pyPESTO (fides or L-BFGS-B),
the starts as Dask tasks (``netdsl.executor``), optional profile likelihoods, and the result
files of ``netdsl fit`` (``report``).

The pyPESTO problem is the objective on its parameters' scales: value and gradient from
``value_and_gradient``, and, when the objective gives a Fisher information matrix, that as the
Hessian (fides then starts from it and switches to BFGS updates after 20 iterations without a
trust-region change, its hybrid scheme; without one fides uses BFGS alone). Starts: the nominal point, then Latin-hypercube points inside the
bounds drawn with the seed. Intervals at 95 %: profile likelihoods (``profile``: the points
where the log-likelihood falls by chi2_1(0.95) / 2 below the best, linearly interpolated
between profile points) or Wald
intervals x ± z sqrt((F^-1)_ii) on scale with F the Fisher information at the best point (a
central-difference Hessian of the gradient where the objective gives none), both mapped to the
linear scale.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from netdsl.calibration.objective import Objective
from netdsl.errors import NetdslError

OPTIMIZERS = ("fides", "lbfgsb")
CONFIDENCE = 0.95
#: the exit flag of a start whose task failed (no flag of fides or scipy)
TASK_FAILED = -100


@dataclass
class FitResult:
    """What a fit found; plain data (``netdsl.fit`` returns it).

    names, scales: the estimated parameters; x [n] the best point on scale, linear [n] the
    same on the linear scale; fval the best objective value (negative log-posterior), llh and
    chi2 at x; fvals [starts] the final value of every start, ascending (the waterfall);
    fevals the objective evaluations over all starts; wall_s the wall time (s);
    intervals: name -> (lower, upper) on the linear scale at ``confidence`` (0.95), by
    ``interval_method`` ("profile" or "fisher"), where they could be computed.
    starts: one dict per start, best first (``start`` its index, 0 the nominal point;
    ``fval``, ``evaluations``, ``wall_s``, ``message``, ``ok``, ``x0`` its start point on
    scale); optimizer and seed as given;
    profiles: name -> (x on scale [k], likelihood ratio [k]) with ``profile``.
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
    starts: list[dict] = field(default_factory=list)
    optimizer: str = "fides"
    seed: int = 0
    profiles: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def fit(objective: Objective, *, starts: int = 20, optimizer: str = "fides", seed: int = 0,
        workers: int | None = None, scheduler: str | None = None, profile: bool = False,
        out: str | Path | None = None, progress: bool = True, executor=None,
        overwrite: bool = True) -> FitResult:
    """Fit ``objective`` by ``starts`` local optimisations from Latin-hypercube points inside
    the bounds (the nominal point first); starts run as Dask tasks on ``workers`` local
    processes or the cluster at ``scheduler`` (one after another when
    ``objective.parallel_inside``), or on ``executor`` (a ``netdsl.executor.Executor``, left
    open). profile adds profile likelihoods and their intervals.
    With ``out`` the tables, plots and result.yaml are written there (docs/guide/calibration.md);
    an earlier fit's there is replaced with ``overwrite``, else refused.
    A start that fails (an infinite value, an error) is reported in ``starts``; all failing is
    a NetdslError."""
    from netdsl.calibration.report import prepare_out, write_fit
    from netdsl.executor import executor_for

    check_options(starts, optimizer, seed)
    check_bounds(objective.estimated)
    folder = prepare_out(out, overwrite) if out is not None else None
    log = sys.stderr if progress else None
    if log is not None:
        est = objective.estimated
        print(f"fit of {len(est.names)} parameters ({', '.join(est.names)}): {starts} starts "
              f"with {optimizer}, seed {seed}" + (", then profiles" if profile else ""),
              file=log)
    began = time.perf_counter()
    problem = pypesto_problem(objective, seed, hessian=optimizer == "fides")
    local = make_optimizer(optimizer)
    if objective.parallel_inside:
        result = _fit_on(None, problem, local, starts, profile, log)
    else:
        with executor_for(executor, workers=workers, scheduler=scheduler, log=log,
                          quiet=log is None) as ex:
            result = _fit_on(ex, problem, local, starts, profile, log)
    fitted = _fit_result(objective, result, optimizer, seed, time.perf_counter() - began)
    if folder is not None:
        write_fit(folder, fitted, objective)
    return fitted


def check_options(starts, optimizer: str, seed) -> None:
    """A NetdslError naming the option when starts, optimizer or seed is not valid."""
    if not isinstance(starts, (int, np.integer)) or starts < 1:
        raise NetdslError(f"--starts {starts}: must be an integer >= 1 (the first start is "
                          "the nominal point)")
    if optimizer not in OPTIMIZERS:
        raise NetdslError(f"--optimizer {optimizer}: expected one of {', '.join(OPTIMIZERS)}")
    if not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 32:
        raise NetdslError(f"--seed {seed}: must be an integer in 0 .. 2**32 - 1")


def _fit_on(executor, problem, local, starts: int, profile: bool, log):
    """The pyPESTO Result of the starts (and profiles) run on executor (None: here)."""
    from pypesto.optimize import OptimizeOptions, minimize

    from netdsl.calibration.engine import NetdslEngine

    # an exception in a start ends its task: the engine reports it (_failed_start)
    engine = NetdslEngine(executor, _start_line, _failed_start, "starts", log)
    result = minimize(problem, local, n_starts=starts, engine=engine,
                      options=OptimizeOptions(allow_failed_starts=False), progress_bar=False)
    failed = [r for r in result.optimize_result.list if not _ok(r)]
    if len(failed) == len(result.optimize_result.list):
        raise NetdslError(f"all {starts} starts failed; start {failed[0].id}: "
                          f"{failed[0].message}")
    if profile:
        _profile(problem, result, local,
                 NetdslEngine(executor, _profile_line, _failed_profile(problem), "profiles",
                              log))
    return result


def pypesto_problem(objective: Objective, seed: int, hessian: bool = True):
    """The pyPESTO Problem of objective on scale: bounds, names, scales, the nominal point as
    the first guess, Latin-hypercube starts drawn with seed; with ``hessian`` the objective's
    Fisher information as the Hessian, where it gives one."""
    import pypesto

    from netdsl.calibration.engine import SeededStarts

    est = objective.estimated
    hess = _Fisher(objective) if hessian and _gives_fisher(objective) else None
    fun = pypesto.Objective(fun=_ValueAndGradient(objective), grad=True, hess=hess,
                            x_names=list(est.names))
    return pypesto.Problem(fun, lb=np.asarray(est.lower, float), ub=np.asarray(est.upper, float),
                           x_guesses=[np.asarray(est.nominal, float)], x_names=list(est.names),
                           x_scales=list(est.scales), startpoint_method=SeededStarts(seed))


def _gives_fisher(objective: Objective) -> bool:
    """Whether objective gives a Fisher information matrix (asked at the nominal point; a
    model that cannot be simulated there says nothing about it)."""
    if type(objective).fisher is Objective.fisher:
        return False
    try:
        return objective.fisher(np.asarray(objective.estimated.nominal, float)) is not None
    except NetdslError:
        return True


def check_bounds(estimated) -> None:
    """A NetdslError when nothing is estimated, or naming the parameter whose bounds on scale
    are not finite or not ordered, or whose nominal value lies outside them."""
    if not estimated.names:
        raise NetdslError("nothing to fit: the problem estimates no parameter (PEtab: "
                          "estimate = 1 in the parameter table)")
    for name, scale, low, high, nominal in zip(estimated.names, estimated.scales,
                                               estimated.lower, estimated.upper,
                                               estimated.nominal):
        where = f"estimated parameter {name}: bounds [{low:g}, {high:g}] on its scale {scale}"
        if not (np.isfinite(low) and np.isfinite(high)):
            raise NetdslError(f"{where}: the starts need finite bounds")
        if not low < high:
            raise NetdslError(f"{where}: the lower bound must be below the upper")
        if not low <= nominal <= high:
            raise NetdslError(f"{where}: the nominal value {nominal:g} lies outside them")


def make_optimizer(name: str):
    """The pyPESTO optimizer of one of OPTIMIZERS."""
    from pypesto.optimize import FidesOptimizer, ScipyOptimizer

    if name == "fides":
        return FidesOptimizer(verbose=logging.ERROR)     # its exit message is reported
    return ScipyOptimizer(method="L-BFGS-B")


class _Wrapper:
    """A callable around an objective. pyPESTO deep-copies its problems: the copy shares
    the objective (a deep copy would rebuild it from its files, ``Objective.__reduce__``);
    pickling to a worker still rebuilds it there."""

    def __init__(self, objective: Objective):
        self.objective = objective

    def __deepcopy__(self, memo):
        return self


class _ValueAndGradient(_Wrapper):
    """(f, g) of an objective at x, for pypesto.Objective(fun=..., grad=True)."""

    def __call__(self, x):
        f, g = self.objective.value_and_gradient(np.asarray(x, float))
        return float(f), np.asarray(g, float)


class _Fisher(_Wrapper):
    """The objective's Fisher information at x, as pyPESTO's Hessian."""

    def __call__(self, x):
        fim = self.objective.fisher(np.asarray(x, float))
        if fim is None:
            raise NetdslError("the objective gave no Fisher information at "
                              f"x = {np.array2string(np.asarray(x), precision=4)}")
        return np.asarray(fim, float)


# ----------------------------------------------------------------------------- starts

def _ok(result) -> bool:
    return result.fval is not None and bool(np.isfinite(result.fval)) and result.x is not None


def _start_line(task, result) -> tuple[str, bool]:
    """``start 3: fval 12.34, 41 evaluations, 0.8 s, converged ...`` or ``start 3: failed:
    why``."""
    if not _ok(result):
        return f"start {task.id}: failed: {_message(result)}", False
    return (f"start {task.id}: fval {result.fval:.6g}, {result.n_fval} evaluations, "
            f"{result.time or 0.0:.2f} s, {_message(result)}"), True


def _message(result) -> str:
    """The optimiser's exit message, saying when it ended at a non-finite value; for a start
    whose task failed (``_failed_start``) the error."""
    text = " ".join(str(result.message or "").split())
    if result.exitflag == TASK_FAILED:
        return text
    if result.fval is not None and not np.isfinite(result.fval) and "finite" not in text:
        text = f"non-finite objective value ({text})" if text else "non-finite objective value"
    return text or f"exit flag {result.exitflag}"


def _failed_start(task, error: str):
    """The OptimizerResult standing in for a start whose task failed (error: why)."""
    from pypesto.result import OptimizerResult

    return OptimizerResult(id=task.id, x0=task.x0, fval=np.inf, exitflag=TASK_FAILED,
                           message=error, n_fval=0, time=0.0)


def _fit_result(objective, result, optimizer: str, seed: int, wall_s: float) -> FitResult:
    """FitResult from the pyPESTO Result (best start first)."""
    est = objective.estimated
    runs = result.optimize_result.list
    best = runs[0]
    x = np.asarray(best.x, float)
    llh, chi2 = _llh_chi2(objective, x)
    rows = [{"start": int(r.id), "fval": float(r.fval) if _ok(r) else float("inf"),
             "evaluations": int(r.n_fval or 0), "wall_s": float(r.time or 0.0),
             "message": _message(r), "ok": _ok(r),
             "x0": [float(v) for v in np.asarray(r.x0, float)]} for r in runs]
    fitted = FitResult(names=tuple(est.names), scales=tuple(est.scales), x=x,
                       linear=est.linear(x), fval=float(best.fval), llh=llh, chi2=chi2,
                       fvals=np.array([r["fval"] for r in rows]),
                       fevals=sum(r["evaluations"] for r in rows), wall_s=wall_s,
                       starts=rows, optimizer=optimizer, seed=int(seed))
    if result.profile_result.list:
        fitted.profiles = _profile_paths(result, est.names)
        fitted.intervals = profile_intervals(fitted.profiles, dict(zip(est.names, est.scales)),
                                             fitted.confidence)
        fitted.interval_method = "profile"
    else:
        fitted.intervals = wald_intervals(objective, x, fitted.confidence)
        fitted.interval_method = "fisher"
    return fitted


def _llh_chi2(objective, x) -> tuple[float, float]:
    """(llh, chi2) at x; NaN for an objective that does not report them."""
    try:
        llh, chi2 = objective.llh_chi2(x)
    except NotImplementedError:
        return float("nan"), float("nan")
    return float(llh), float(chi2)


# ----------------------------------------------------------------------------- intervals

def wald_intervals(objective: Objective, x, confidence: float = CONFIDENCE
                   ) -> dict[str, tuple[float, float]]:
    """name -> (lower, upper) on the linear scale: x ± z sqrt((F^-1)_ii) on scale, z the
    two-sided normal quantile, F the Fisher information at x (a central-difference Hessian
    of the gradient where the objective gives none). A parameter in a direction where F is
    singular gets (-inf, inf) on scale."""
    from scipy.stats import norm

    est = objective.estimated
    x = np.asarray(x, float)
    fim = objective.fisher(x)
    fim = gradient_hessian(objective, x) if fim is None else np.asarray(fim, float)
    half = norm.ppf(0.5 + confidence / 2.0) * np.sqrt(_variances(fim))
    low, high = est.linear(x - half), est.linear(x + half)
    return {n: (float(lo), float(hi)) for n, lo, hi in zip(est.names, low, high)}


def _variances(fim: np.ndarray) -> np.ndarray:
    """diag(F^-1) [n] of a symmetric F [n, n]; inf for parameters in F's null space."""
    fim = 0.5 * (fim + fim.T)
    if not np.all(np.isfinite(fim)):
        return np.full(len(fim), np.inf)
    values, vectors = np.linalg.eigh(fim)
    null = values <= 1e-10 * max(values.max(), 0.0)
    var = (vectors[:, ~null] ** 2 / values[~null]).sum(axis=1)
    unidentified = (vectors[:, null] ** 2).sum(axis=1) > 1e-12
    return np.where(unidentified, np.inf, var)


def gradient_hessian(objective: Objective, x, rel_step: float = 1e-5) -> np.ndarray:
    """[n, n] central differences of the gradient at x (step rel_step max(1, |x_i|) on
    scale), symmetrised."""
    x = np.asarray(x, float)
    columns = []
    for i in range(len(x)):
        h = rel_step * max(1.0, abs(x[i]))
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        columns.append((objective.value_and_gradient(up)[1]
                        - objective.value_and_gradient(down)[1]) / (2.0 * h))
    hess = np.array(columns, float).T
    return 0.5 * (hess + hess.T)


def _profile(problem, result, local, engine) -> None:
    """Profile every parameter from the best start into result.profile_result."""
    from pypesto.profile import ProfileOptions, parameter_profile

    parameter_profile(problem, result, local, engine=engine, progress_bar=False,
                      profile_options=ProfileOptions(whole_path=False,
                                                     step_size_precheck_mode="off"))


def _profile_line(task, result) -> tuple[str, bool]:
    side = "down" if task.par_direction < 0 else "up"
    name = task.problem.x_names[task.i_par]
    return f"profile of {name} ({side}): {len(result['profile'].ratio_path)} points", True


def _failed_profile(problem):
    def failed(task, error: str):
        name = problem.x_names[task.i_par]
        raise NetdslError(f"the profile of {name} failed: {error} (without --profile the "
                          "intervals come from the Fisher information)")
    return failed


def _profile_paths(result, names) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (x on scale [k], likelihood ratio [k]) of every profiled parameter."""
    paths = {}
    for i, name in enumerate(names):
        prof = result.profile_result.list[-1][i]
        if prof is not None:
            paths[name] = (np.asarray(prof.x_path[i], float),
                           np.asarray(prof.ratio_path, float))
    return paths


def profile_intervals(profiles: dict, scales: dict[str, str], confidence: float = CONFIDENCE
                      ) -> dict[str, tuple[float, float]]:
    """name -> (lower, upper) on the linear scale (scales: name -> scale) where each
    profile's log-likelihood ratio crosses -chi2_1(confidence) / 2 (a bound where the profile
    ends inside the region)."""
    from pypesto.profile import calculate_approximate_ci, chi2_quantile_to_ratio

    from netdsl.calibration.scales import to_linear

    threshold = np.log(chi2_quantile_to_ratio(confidence))
    intervals = {}
    for name, (xs, ratios) in profiles.items():
        order = np.argsort(xs)
        with np.errstate(divide="ignore"):     # interpolated in the log-likelihood
            low, high = calculate_approximate_ci(xs[order], np.log(ratios[order]), threshold)
        lo, hi = to_linear([low, high], [scales[name]] * 2)
        intervals[name] = (float(lo), float(hi))
    return intervals
