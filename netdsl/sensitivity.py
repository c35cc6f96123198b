"""Global sensitivity analysis with SALib (`netdsl sensitivity`).

``analyse(names, bounds, evaluate, method, samples)`` is the one code path: SALib draws the
samples X [n, d] in the box ``bounds`` (Sobol: Saltelli/Sobol' sequence, N (2d + 2) points;
Morris: N trajectories of d + 1 points, 4 levels; FAST: N d points), ``evaluate(X) -> Y [n]``
computes the output, SALib computes the indices (confidence intervals at 95 %, bootstrap with
100 resamples, seeded).

What ``evaluate`` is:

- a network (``.net``): the observed species at the steady state (``at_equilibrium``) or at
  ``t_end`` of the well-mixed system. Every varied name (a parameter, including one used as a
  Hill default or rule option such as ``defaults n = n_hill``, or an input: a prescribed
  species or X, Y, Z, t, tr_sigma, J, theta) becomes an input *column* of the compiled
  kernels, so the samples are batches of points: chunks of ``CHUNK_EQUILIBRIUM`` samples,
  whose steady states are found at once (``netdsl.chemistry.steady``: pseudo-transient
  continuation, then damped Newton on the analytic Jacobian, vectorized over the points, each
  point's iteration its own), or of
  ``CHUNK_TIME_COURSE`` samples integrated one by one by the compiled adaptive integrator. The
  chunks run in this process, or each as a Dask task on the executor (``--workers``,
  ``--scheduler``, or a local cluster when the first chunk predicts more than
  ``DASK_AFTER_S`` for the rest); the numbers are the same wherever they run. Only the
  network's own kernels are compiled (rates, Jacobian, d rates/d inputs, prescribed inputs;
  the backward-Euler point driver only if a point needs the one-point fallback).
  The local sensitivity at the nominal point (each varied name at its model
  value, or its range's midpoint when that lies outside the range) comes from the implicit
  function theorem, dc*/du = -J^-1 d rates/du (equilibrium), or from central differences
  (t_end).
- a scene (``.toml``): a column of summary.csv at an output time (``theta_max@8``), each
  sample one scene run (``--set NAME=value``) as a task on the Dask executor.

Outputs: ``indices.csv`` (``parameter, low, high, nominal, S1, S1_conf, ST, ST_conf``, for
Morris ``mu_star, mu_star_conf, sigma, mu``, then ``local_dY_du`` and ``local_range_effect`` =
dY/du (high - low)), for Sobol ``second_order.csv`` (``parameter_1, parameter_2, S2, S2_conf``),
``samples.csv`` (every sample and its output) and (``plot``) ``indices.png`` (the indices as bars with
their confidence intervals beside the local effects).
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from dataclasses import dataclass, replace
from itertools import product
from pathlib import Path

import numpy as np

from netdsl.errors import NetdslError, SolverError

METHODS = ("sobol", "morris", "fast")
MORRIS_LEVELS = 4
FAST_M = 4


# ----------------------------------------------------------------------------- input

def parse_vary(items: list[str]) -> dict[str, tuple[float, float]]:
    """['kd=0.5:2', 'TGFb=0.3:0.7'] -> {'kd': (0.5, 2.0), 'TGFb': (0.3, 0.7)}."""
    box: dict[str, tuple[float, float]] = {}
    for item in items:
        name, sep, spec = item.partition("=")
        name = name.strip()
        parts = spec.split(":")
        try:
            if not sep or not name or len(parts) != 2:
                raise ValueError
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise NetdslError(f"--vary {item!r}: expected NAME=LOW:HIGH, e.g. kd=0.5:2") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise NetdslError(f"--vary {item!r}: bounds must be finite numbers")
        if not lo < hi:
            raise NetdslError(f"--vary {item!r}: empty range (LOW must be below HIGH)")
        if name in box:
            raise NetdslError(f"--vary {name}: given twice")
        box[name] = (lo, hi)
    if not box:
        raise NetdslError("nothing to vary: give at least one --vary NAME=LOW:HIGH")
    return box


def parse_observe_at(text: str) -> tuple[str, float | None]:
    """'theta_max@8' -> ('theta_max', 8.0); 'theta_max' -> ('theta_max', None) (final time)."""
    name, sep, at = text.partition("@")
    if not sep:
        return name.strip(), None
    try:
        return name.strip(), float(at)
    except ValueError:
        raise NetdslError(f"--observe {text!r}: expected COLUMN@TIME, e.g. theta_max@8") from None


# ----------------------------------------------------------------------------- SALib

@dataclass
class Analysis:
    method: str
    names: list[str]
    bounds: list[tuple[float, float]]
    X: np.ndarray
    Y: np.ndarray
    indices: dict              # SALib's result (numpy arrays by name)


def _problem(names, bounds) -> dict:
    return {"num_vars": len(names), "names": list(names),
            "bounds": [[float(lo), float(hi)] for lo, hi in bounds]}


def sample(names, bounds, method: str, samples: int, seed: int = 0) -> np.ndarray:
    """SALib's sample X [n, d] for the method (see the module docstring)."""
    problem = _problem(names, bounds)
    if method not in METHODS:
        raise NetdslError(f"--method {method!r}: expected one of {', '.join(METHODS)}")
    if samples < 2:
        raise NetdslError(f"--samples {samples}: must be >= 2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # SALib's advice on powers of 2 and the like
        if method == "sobol":
            from SALib.sample import sobol
            return sobol.sample(problem, samples, calc_second_order=len(names) > 1, seed=seed)
        if method == "morris":
            from SALib.sample import morris
            return morris.sample(problem, samples, num_levels=MORRIS_LEVELS, seed=seed)
        from SALib.sample import fast_sampler
        if samples <= 4 * FAST_M**2:
            raise NetdslError(f"--samples {samples}: FAST needs more than {4 * FAST_M**2}")
        return fast_sampler.sample(problem, samples, M=FAST_M, seed=seed)


def indices(names, bounds, method: str, X: np.ndarray, Y: np.ndarray, seed: int = 0) -> dict:
    """SALib's analysis of the outputs Y [n] of the samples X. Its bootstrap is seeded with
    seed + 1: SALib's Sobol and FAST analyses take a seed of 0 as none (unrepeatable
    confidence intervals)."""
    problem = _problem(names, bounds)
    seed = seed + 1
    Y = np.asarray(Y, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(Y)):
        raise SolverError(f"{int((~np.isfinite(Y)).sum())} of {Y.size} model evaluations "
                          "are not finite")
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore")
        if method == "sobol":
            from SALib.analyze import sobol
            return dict(sobol.analyze(problem, Y, calc_second_order=len(names) > 1,
                                      print_to_console=False, seed=seed))
        if method == "morris":
            from SALib.analyze import morris
            return dict(morris.analyze(problem, np.asarray(X), Y, num_levels=MORRIS_LEVELS,
                                       print_to_console=False, seed=seed))
        from SALib.analyze import fast
        return dict(fast.analyze(problem, Y, M=FAST_M, print_to_console=False, seed=seed))


def analyse(names, bounds, evaluate, method: str = "sobol", samples: int = 1024,
            seed: int = 0) -> Analysis:
    """Sample, evaluate (X [n, d] -> Y [n]) and analyse: the one path of every analysis."""
    X = sample(names, bounds, method, samples, seed)
    Y = np.asarray(evaluate(X), dtype=np.float64).reshape(-1)
    if Y.shape != (X.shape[0],):
        raise NetdslError(f"expected {X.shape[0]} outputs, got {Y.shape}")
    return Analysis(method, list(names), list(bounds), X, Y, indices(names, bounds, method,
                                                                        X, Y, seed))


# ----------------------------------------------------------------------------- networks

#: samples per chunk: the unit of work of a network's evaluation, in process or as one Dask
#: task (steady states: about 40 ms of CPU for the aneurysm network; a time course per sample
#: is dearer, so its chunks are smaller). Chunks bound the memory of the batched Jacobians
#: [chunk, ns, ns], and their boundaries are fixed by the sample index, so the numbers do not
#: depend on where a chunk runs.
CHUNK_EQUILIBRIUM = 4096
CHUNK_TIME_COURSE = 256
#: without --workers/--scheduler the chunks after the first go to a local Dask cluster when
#: the first chunk's speed predicts more than this (s) for them in this process: below it the
#: cluster's start-up and the workers' kernel loading (a few seconds) would eat the gain
DASK_AFTER_S = 30.0


class NetworkModel:
    """The observed species of a network as a vectorized function of the varied names.

    ``model(X [n, d]) -> Y [n]`` evaluates the samples in chunks (``chunk`` samples; default
    ``CHUNK_EQUILIBRIUM`` or ``CHUNK_TIME_COURSE``), each chunk vectorized: in this process, or
    as Dask tasks on ``executor`` (every chunk) or, when no executor is given, on a local
    cluster started for the rest once the first chunk predicts more than ``DASK_AFTER_S``.
    Each worker builds the model once from the same arguments (the model file must be
    readable there) and loads the compiled kernels from the cache.
    """

    def __init__(self, model: str | Path, observe: str, vary: dict[str, tuple[float, float]], *,
                 at_equilibrium: bool = False, t_end: float | None = None,
                 settings: dict[str, str] | None = None, rtol: float = 1e-8,
                 chunk: int | None = None, executor=None, log=sys.stderr):
        from netdsl.codegen import compile_system
        from netdsl.formats import load_model

        if at_equilibrium == (t_end is not None):
            raise NetdslError("give one of --at-equilibrium and --t-end T")
        if t_end is not None and not t_end > 0:
            raise NetdslError(f"--t-end {t_end:g}: must be positive")
        self.t_end, self.rtol = t_end, rtol
        #: the arguments a worker rebuilds this model from (``network_chunk``)
        self.spec = {"model": str(Path(model).resolve()), "observe": observe,
                     "vary": dict(vary), "at_equilibrium": at_equilibrium, "t_end": t_end,
                     "settings": dict(settings or {}), "rtol": rtol}
        self.chunk = chunk or (CHUNK_EQUILIBRIUM if t_end is None else CHUNK_TIME_COURSE)
        if self.chunk < 1:
            raise NetdslError(f"chunk {self.chunk}: must be >= 1")
        self.executor, self.log = executor, log
        network = load_model(model)
        params, inputs = network.split_assignments(settings or {})
        self.names, self.bounds = list(vary), [vary[n] for n in vary]
        _check_varied(network, self.names, params, inputs, model)
        self.nominal = _nominal(network, params, inputs, self.names, self.bounds)
        system = self.system = _batched_system(network, params, inputs, vary, self.nominal)
        self.states = [s.name for s in system.states]
        if observe not in self.states:
            raise NetdslError(f"--observe {observe}: no solved species of that name "
                              f"(species: {', '.join(self.states)})")
        self.observe, self.k = observe, self.states.index(observe)
        self.compiled = compile_system(system)
        self.columns = [self.compiled.input_index(n) for n in self.names]
        self.base_row = system.input_row(inputs)
        self.p = np.array(system.param_values, dtype=np.float64)

    def rows(self, X: np.ndarray) -> np.ndarray:
        """Input rows [n, nf] for the samples X [n, d] (prescribed columns filled)."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        rows = np.repeat(self.base_row[None], X.shape[0], axis=0)
        rows[:, self.columns] = X
        return self.compiled.prescribe(rows, self.p)

    def states_at(self, X: np.ndarray, first: int = 0) -> np.ndarray:
        """All species [n, ns] at the samples X [n, d], one vectorized batch; errors name the
        sample as first + its row."""
        rows = self.rows(X)
        if self.t_end is None:
            from netdsl.chemistry.steady import steady_states
            return steady_states(self.compiled, rows, self.p, first=first)
        from netdsl.chemistry.wellmixed import simulate_well_mixed

        c0 = np.array(self.system.initial or np.zeros(self.compiled.ns), dtype=np.float64)
        out = np.empty((rows.shape[0], self.compiled.ns))
        for i, row in enumerate(rows):
            try:
                _, c = simulate_well_mixed(self.compiled, c0, row, self.p, self.t_end,
                                           self.t_end, rtol=self.rtol, atol=self.rtol * 1e-3)
            except SolverError as err:
                raise SolverError(f"sample {first + i}: {err}") from None
            out[i] = c[-1]
        return out

    def evaluate(self, X: np.ndarray, first: int = 0) -> np.ndarray:
        """Y [n]: the observed species at the samples X [n, d] (one chunk)."""
        return self.states_at(X, first)[:, self.k]

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Y [n] at the samples X [n, d], chunk by chunk (see the class docstring)."""
        from netdsl.executor import Executor, default_workers

        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        starts = list(range(0, X.shape[0], self.chunk))
        Y = np.empty(X.shape[0])
        if self.executor is not None:
            self._on_dask(self.executor, X, starts, Y)
            return Y
        if not starts:
            return Y
        clock = time.perf_counter()
        Y[:self.chunk] = self.evaluate(X[:self.chunk])
        rest = (time.perf_counter() - clock) * (len(starts) - 1)
        if rest > DASK_AFTER_S and default_workers() > 1:
            self._say(f"{X.shape[0] - self.chunk} samples left, about {rest:.0f} s in this "
                      f"process (more than {DASK_AFTER_S:g} s): on a local Dask cluster")
            with Executor(log=self.log) as ex:
                self._on_dask(ex, X, starts[1:], Y)
        else:
            for s in starts[1:]:
                Y[s:s + self.chunk] = self.evaluate(X[s:s + self.chunk], s)
        return Y

    def _on_dask(self, executor, X, starts, Y) -> None:
        """Y[chunk] for every chunk start, each chunk one task ``network_chunk``."""
        tasks = {s: (self.spec, X[s:s + self.chunk], s) for s in starts}
        done = 0
        for s, value, error in executor.run(network_chunk, tasks):
            if error is not None:
                raise SolverError(f"samples {s} to {min(s + self.chunk, X.shape[0]) - 1}: "
                                  f"{error}")
            Y[s:s + self.chunk] = value
            done += 1
            if done % max(1, len(tasks) // 10) == 0:
                self._say(f"  {done} of {len(tasks)} chunks")

    def _say(self, text: str) -> None:
        if self.log is not None:
            print(text, file=self.log)

    def local(self) -> np.ndarray:
        """dY/du [d] at the nominal point (implicit function theorem, or central differences
        for t_end)."""
        x0 = np.array(self.nominal)[None]
        if self.t_end is None:
            from netdsl.chemistry.steady import steady_states
            rows = self.rows(x0)
            c = steady_states(self.compiled, rows, self.p)
            J = self.compiled.jacobian(c, rows, self.p)[0]
            du = self.compiled.d_inputs(c, rows, self.p)[0][:, self.columns]
            try:
                return -np.linalg.solve(J, du)[self.k]
            except np.linalg.LinAlgError:
                return np.full(len(self.names), math.nan)
        h = np.array([1e-5 * (hi - lo) for lo, hi in self.bounds])
        X = np.repeat(x0, 2 * len(h), axis=0)
        for j, hj in enumerate(h):
            X[2 * j, j] += hj
            X[2 * j + 1, j] -= hj
        Y = self.evaluate(X)
        return (Y[0::2] - Y[1::2]) / (2 * h)


#: the model a worker process built last (rebuilt when a task brings other arguments)
_WORKER_MODEL: dict[str, NetworkModel] = {}


def network_chunk(spec: dict, X: np.ndarray, first: int) -> np.ndarray:
    """Dask task: Y [n] of the samples X [n, d] (the chunk starting at sample first) of the
    model ``NetworkModel(**spec)``, built once per worker process."""
    key = repr(sorted(spec.items()))
    model = _WORKER_MODEL.get(key)
    if model is None:
        _WORKER_MODEL.clear()
        model = _WORKER_MODEL[key] = NetworkModel(**spec, log=None)
    return model.evaluate(X, first)


def _check_varied(network, names: list[str], params: dict, inputs: dict, model) -> None:
    """Each varied name must be a parameter or an input of the network, not also fixed."""
    from netdsl.network.odesystem import RESERVED

    for name in names:
        if name not in network.params and name not in network.prescribed_species \
                and name not in RESERVED:
            raise NetdslError(
                f"--vary {name}: not a parameter or input of {network.file or model} "
                f"(parameters: {', '.join(network.params) or 'none'}; inputs: "
                f"{', '.join(network.prescribed_species + list(RESERVED))})")
        if name in params or name in inputs:
            raise NetdslError(f"--vary {name}: also fixed by --set/--input")


def _nominal(network, params: dict, inputs: dict, names: list[str], bounds) -> list[float]:
    """The nominal point: each name's model value when inside its range, else the midpoint."""
    base = network.to_ode_system(params)
    row0 = base.with_fixed_inputs(inputs).input_row(inputs)
    model_value = dict(zip((s.name for s in base.params), base.param_values))
    model_value.update(zip((s.name for s in base.inputs), row0))
    nominal = []
    for name, (lo, hi) in zip(names, bounds):
        v = model_value.get(name, math.nan)
        nominal.append(v if lo <= v <= hi else 0.5 * (lo + hi))
    return nominal


def _batched_system(network, params: dict, inputs: dict, vary: dict, nominal: list[float]):
    """The ODE system with every varied name an input column, checked valid on the whole box
    (rates at its corners, Hill terms on every corner)."""
    varied_params = [n for n in vary if n in network.params]
    varied_inputs = [n for n in vary if n not in network.params]
    for corner in (0, 1):
        network.to_ode_system({**params, **{n: vary[n][corner] for n in varied_params}})
    system = network.to_ode_system(
        {**params, **{n: v for n, v in zip(vary, nominal) if n in varied_params}})
    system = system.with_fixed_inputs(list(inputs) + varied_inputs)
    system = _params_as_inputs(system, varied_params, varied_inputs)
    _check_hill_box(system, dict(vary))
    return system


def _params_as_inputs(system, varied_params: list[str], varied_inputs: list[str]):
    """The system with the varied parameters moved from p into input columns (same symbols),
    so each point of a batch can have its own values."""
    import sympy as sp

    move = [s for s in system.params if s.name in varied_params]
    keep = [(s, v) for s, v in zip(system.params, system.param_values) if s not in move]
    inputs = list(system.inputs)
    for name in varied_inputs:            # an input the rates do not read still gets a column
        if sp.Symbol(name) not in inputs:
            inputs.append(sp.Symbol(name))
    return replace(system, inputs=tuple(inputs) + tuple(move),
                   params=tuple(s for s, _ in keep), param_values=tuple(v for _, v in keep))


def _check_hill_box(system, box: dict[str, tuple[float, float]]) -> None:
    """Every Hill term must have valid (n, EC50) on every corner of the varied box."""
    import sympy as sp

    from netdsl.network.functions import Hill, check_hill_parameters

    values = {s: sp.Float(v) for s, v in zip(system.params, system.param_values)}
    for h in set().union(*(e.atoms(Hill) for e in (*system.rhs, *system.prescribed.values()))):
        args = [a.xreplace(values) for a in h.args[1:]]
        free = sorted({s.name for a in args for s in a.free_symbols} & set(box))
        for corner in product(*(box[n] for n in free)):
            point = {sp.Symbol(n): sp.Float(v) for n, v in zip(free, corner)}
            n, ec50 = (a.xreplace(point) for a in args)
            if not (n.is_Number and ec50.is_Number):
                continue
            why = check_hill_parameters(float(n), float(ec50))
            if why:
                at = ", ".join(f"{k} = {v:g}" for k, v in zip(free, corner))
                raise NetdslError(f"--vary: the Hill term {h} is invalid at {at}: {why}")


# ----------------------------------------------------------------------------- scenes

def scene_sample(scene_path: str, settings: dict[str, str], column: str,
                 at: float | None) -> float:
    """Worker task: run the scene with settings in a temporary folder, return summary.csv's
    column at output time at (None: the last); raises NetdslError when it fails."""
    import tempfile

    from netdsl.driver import run_plan
    from netdsl.output.reader import read_summary
    from netdsl.scene.plan import make_plan
    from netdsl.scene.schema import load_scene

    with tempfile.TemporaryDirectory(prefix="netdsl-sample-") as tmp:
        run_plan(make_plan(load_scene(scene_path, settings)), tmp, progress=False,
                 settings=settings)
        summary = read_summary(tmp)
    return summary_value(summary, column, at)


def summary_value(summary: dict, column: str, at: float | None) -> float:
    if column not in summary:
        raise NetdslError(f"--observe {column}: no such column of summary.csv (columns: "
                          f"{', '.join(summary)})")
    t = summary["t"]
    if at is None:
        return float(summary[column][-1])
    hits = np.flatnonzero(np.abs(t - at) <= 1e-9 * max(1.0, abs(at)))
    if hits.size == 0:
        raise NetdslError(f"--observe {column}@{at:g}: t = {at:g} is not an output time "
                          f"(outputs at {', '.join(f'{x:g}' for x in t)})")
    return float(summary[column][hits[0]])


def summary_columns_of(scene) -> list[str] | None:
    """The columns summary.csv of this scene will have (None when they cannot be told)."""
    from netdsl.formats import load_model
    from netdsl.output.writers import summary_columns

    extra = ["inner_radius_z0"] if scene["mesh.builtin"] == "tube" else []
    if not scene.has_model:                                # mechanics alone: no species
        return ["t", *summary_columns([], extra, mechanics_only=True)]
    try:
        network = load_model(scene.model_path)
        system = network.to_ode_system(scene["parameters"])
    except NetdslError:
        return None                # reported by the runs themselves
    species = [s.name for s in system.states] + [s.name for s in system.prescribed]
    return ["t", *summary_columns(species, extra)]


class SceneModel:
    """A summary.csv column at an output time as a function of scene settings (Dask tasks)."""

    def __init__(self, scene: str | Path, observe: str, vary: dict[str, tuple[float, float]], *,
                 settings: dict[str, str] | None = None, executor=None, log=sys.stderr):
        from netdsl.scene.schema import load_scene
        from netdsl.sweep import check_keys

        self.scene = str(Path(scene).resolve())
        self.settings = dict(settings or {})
        self.column, self.at = parse_observe_at(observe)
        self.names, self.bounds = list(vary), [vary[n] for n in vary]
        check_keys(self.scene, self.settings, self.names, "--vary")
        base = load_scene(self.scene, self.settings)
        end, every = base["time.end"], base["time.output_every"]
        if self.at is not None:
            if not 0 <= self.at <= end * (1 + 1e-12):
                raise NetdslError(f"--observe {observe}: t = {self.at:g} lies outside the run "
                                  f"(time.end = {end:g})")
            k = round(self.at / every)
            if abs(k * every - self.at) > 1e-9 * max(1.0, self.at) and \
                    abs(self.at - end) > 1e-9 * max(1.0, end):
                raise NetdslError(f"--observe {observe}: t = {self.at:g} is not an output "
                                  f"time (time.output_every = {every:g}, time.end = {end:g})")
        known = summary_columns_of(base)
        if known is not None and self.column not in known:
            raise NetdslError(f"--observe {observe}: no column {self.column!r} in summary.csv "
                              f"(columns: {', '.join(known)})")
        for corner in (0, 1):             # values of the right type for every key
            load_scene(self.scene, {**self.settings,
                                    **{n: repr(float(b[corner])) for n, b in vary.items()}})
        self.nominal = [0.5 * (lo + hi) for lo, hi in self.bounds]
        self.executor, self.log = executor, log

    def __call__(self, X: np.ndarray) -> np.ndarray:
        tasks = {i: (self.scene, {**self.settings, **{n: repr(float(v)) for n, v in
                                                     zip(self.names, x)}}, self.column, self.at)
                 for i, x in enumerate(np.atleast_2d(X))}
        from netdsl.executor import TaskProgress

        Y = np.full(len(tasks), math.nan)
        progress = TaskProgress(len(tasks), "samples", self.log)
        for i, value, error in self.executor.run(scene_sample, tasks):
            if error is not None:
                at = ", ".join(f"{k}={v}" for k, v in tasks[i][1].items() if k in self.names)
                raise NetdslError(f"sample {i} ({at}) failed: {error}")
            Y[i] = value
            progress.finished()
        return Y

    def local(self) -> np.ndarray:
        return np.full(len(self.names), math.nan)     # not computed (2d extra scene runs)


# ----------------------------------------------------------------------------- outputs

def index_rows(a: Analysis, nominal, local) -> tuple[list[str], list[list]]:
    """Header and rows of indices.csv."""
    si = a.indices
    if a.method == "morris":
        cols = ["mu_star", "mu_star_conf", "sigma", "mu"]
    else:
        cols = ["S1", "S1_conf", "ST", "ST_conf"]
    header = ["parameter", "low", "high", "nominal", *cols, "local_dY_du", "local_range_effect"]
    rows = []
    for j, name in enumerate(a.names):
        lo, hi = a.bounds[j]
        rows.append([name, lo, hi, float(nominal[j]),
                     *(float(np.asarray(si[c])[j]) for c in cols),
                     float(local[j]), float(local[j]) * (hi - lo)])
    return header, rows


OUTPUT_FILES = ("indices.csv", "second_order.csv", "samples.csv", "indices.png")


def write_outputs(a: Analysis, out: str | Path, nominal, local, output_name: str,
                  title: str, plot: bool = False) -> list[list]:
    """indices.csv, second_order.csv (Sobol, d > 1), samples.csv and (``plot``) indices.png
    in out (an existing folder)."""
    from netdsl.output.writers import write_csv

    out = Path(out)
    header, rows = index_rows(a, nominal, local)
    write_csv(out / "indices.csv", header, rows)
    if a.method == "sobol" and "S2" in a.indices:
        S2, S2c = np.asarray(a.indices["S2"]), np.asarray(a.indices["S2_conf"])
        pairs = [[a.names[i], a.names[j], float(S2[i, j]), float(S2c[i, j])]
                 for i in range(len(a.names)) for j in range(i + 1, len(a.names))]
        write_csv(out / "second_order.csv", ["parameter_1", "parameter_2", "S2", "S2_conf"],
                  pairs)
    write_csv(out / "samples.csv", [*a.names, output_name],
              np.column_stack([a.X, a.Y]).tolist())
    if plot:
        plot_indices(a, header, rows, out / "indices.png", title)
    return rows


def plot_indices(a: Analysis, header, rows, path: Path, title: str) -> None:
    from netdsl.output.plots import _figure, save

    plt = _figure()
    fig, (ax, axl) = plt.subplots(1, 2, figsize=(10, 3.8),
                                  gridspec_kw={"width_ratios": [2, 1]})
    x = np.arange(len(rows))
    col = {h: i for i, h in enumerate(header)}
    if a.method == "morris":
        bars = [("mu_star", "mu_star_conf", "mu*"), ("sigma", None, "sigma")]
    else:
        bars = [("S1", "S1_conf", "S1 (first order)"), ("ST", "ST_conf", "ST (total)")]
    width = 0.38
    for k, (name, conf, label) in enumerate(bars):
        y = [r[col[name]] for r in rows]
        err = [r[col[conf]] for r in rows] if conf else None
        ax.bar(x + (k - 0.5) * width, y, width, yerr=err, capsize=3, label=label)
    ax.set_xticks(x, [r[0] for r in rows], rotation=30, ha="right")
    ax.set_ylabel("index" if a.method != "morris" else "elementary effect")
    ax.set_title(f"{a.method}: {len(a.Y)} evaluations (95 % CI)", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    effect = [r[col["local_range_effect"]] for r in rows]
    axl.barh(x, effect, color="gray")
    axl.set_yticks(x, [r[0] for r in rows])
    axl.invert_yaxis()                          # the first parameter on top
    axl.axvline(0, color="k", lw=0.8)
    axl.set_title("local: dY/du x (high - low)", fontsize=10)
    axl.grid(alpha=0.3, axis="x")
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)


def run_sensitivity(model: str | Path, observe: str, vary: dict[str, tuple[float, float]],
                    out: str | Path, *, method: str = "sobol", samples: int | None = None,
                    at_equilibrium: bool = False, t_end: float | None = None,
                    settings: dict[str, str] | None = None, seed: int = 0, executor=None,
                    overwrite: bool = True, plot: bool = False,
                    log=sys.stderr) -> tuple[Analysis, list[list]]:
    """The command: a network (vectorized chunks, on executor when given) or a scene (Dask
    tasks on executor); writes the outputs into out (an earlier sensitivity's outputs there
    are replaced with ``overwrite``, refused otherwise: `netdsl.output.writers.claim_folder`)
    and, with ``plot``, indices.png."""
    from netdsl.output.writers import claim_folder

    if method not in METHODS:
        raise NetdslError(f"--method {method!r}: expected one of {', '.join(METHODS)}")
    scene = str(model).endswith(".toml")
    if samples is None:
        samples = 32 if scene else 1024
    if scene:
        if at_equilibrium or t_end is not None:
            raise NetdslError("--at-equilibrium and --t-end are for networks; on a scene "
                              "give the time in --observe COLUMN@TIME")
        fn = SceneModel(model, observe, vary, settings=settings, executor=executor, log=log)
        what = f"{observe}"
    else:
        fn = NetworkModel(model, observe, vary, at_equilibrium=at_equilibrium, t_end=t_end,
                          settings=settings, executor=executor, log=log)
        held = ", ".join(f"{k} = {v}" for k, v in (settings or {}).items())
        what = (f"{observe} at {'equilibrium' if t_end is None else f't = {t_end:g}'}"
                + (f" ({held})" if held else ""))
    sample(fn.names, fn.bounds, method, samples, seed)       # check the options first
    if method == "sobol" and samples & (samples - 1):
        low = 1 << (samples.bit_length() - 1)
        warnings.warn(f"--samples {samples}: Sobol' sampling is balanced only for a power of "
                      f"2; use --samples {low} or {2 * low} (with {samples} the indices are "
                      "less accurate for the same cost)")
    earlier = [Path(out) / name for name in OUTPUT_FILES if (Path(out) / name).exists()]
    claim = dict(blocks=bool(earlier), overwrite=overwrite)
    claim_folder(out, "sensitivity", earlier, **claim, create=False)    # before any work
    local = fn.local()              # (networks: also compiles the kernels before any timing)
    analysis = analyse(fn.names, fn.bounds, fn, method, samples, seed)
    claim_folder(out, "sensitivity", earlier, **claim)
    rows = write_outputs(analysis, out, fn.nominal, local, observe,
                         f"{Path(model).name}: {what}", plot=plot)
    return analysis, rows
