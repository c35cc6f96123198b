"""Scene-level calibration (docs/guide/scene-calibration.md): the negative log-likelihood of
measured quantities of a finite-element run (summary.csv columns, tube measures at a reference
Z) as an ``Objective`` of estimated scene keys and model parameters.

The gradient is by finite differences of whole runs: with the relative step δ each estimated
x_j (on its scale) moves by h_j (log: δ, log10: δ / ln 10, lin: δ |x_j|, or δ (upper - lower)
at x_j = 0), so that its linear value moves by the relative δ; forward differences take n + 1
runs, central 2n + 1, and the runs of one gradient are Dask tasks (``netdsl.executor``). The
simulations' differences give dy/dx [m, n], and the gradient is the likelihood's exact
d nllh/dy times dy/dx; the Fisher information is JᵀJ with J the same differences of the
weighted residuals. Runs are cached by parameter vector; each runs in its own temporary
folder, removed after its values are read.
"""

from __future__ import annotations

import math
import sys
import tempfile
from collections import OrderedDict
from pathlib import Path

import numpy as np

from netdsl.calibration.likelihood import terms
from netdsl.calibration.objective import Objective
from netdsl.calibration.scene_file import Calibration, read_calibration

#: parameter vectors whose simulations are kept (an optimiser asks value and gradient at the
#: same point, and a line search returns to earlier points)
CACHE_SIZE = 256


def inner_radius_at(mesh, u: np.ndarray, z: float) -> float:
    """Mean deformed radius (mm) of the inner wall at the reference Z = z (mm), linear
    between the axial stations of the mesh."""
    inner = mesh.boundary_vertices("inner")
    x = mesh.points[inner] + np.asarray(u, dtype=np.float64)[inner]
    scale = max(np.ptp(mesh.points[:, 2]), 1.0)
    key = np.round(mesh.points[inner, 2] / (1e-9 * scale)).astype(np.int64)
    stations, of = np.unique(key, return_inverse=True)
    radius = np.bincount(of, weights=np.hypot(x[:, 0], x[:, 1])) / np.bincount(of)
    z_ref = np.bincount(of, weights=mesh.points[inner, 2]) / np.bincount(of)
    return float(np.interp(z, z_ref, radius))


def thickness_at(mesh, u: np.ndarray, z: float) -> float:
    """Deformed wall thickness (mm) at the reference Z = z (mm), linear between stations."""
    from netdsl.output.tube import thickness_vs_z

    z_ref, _ = thickness_vs_z(mesh, np.zeros_like(mesh.points))
    return float(np.interp(z, z_ref, thickness_vs_z(mesh, u)[1]))


MEASURE = {"thickness": thickness_at, "inner_radius": inner_radius_at}


def scene_run(scene: str, settings: dict, observables: dict, names: tuple, times) -> np.ndarray:
    """Dask task: run the scene with settings in a temporary folder; the simulated value [m]
    of each measurement (observable names[i] at times[i]). Raises NetdslError on failure."""
    from netdsl.driver import run_plan
    from netdsl.output.reader import read_run
    from netdsl.scene.plan import make_plan
    from netdsl.scene.schema import load_scene
    from netdsl.sensitivity import summary_value

    plan = make_plan(load_scene(scene, settings))
    with tempfile.TemporaryDirectory(prefix="netdsl-fit-") as tmp:
        run_plan(plan, tmp, progress=False, settings=settings)
        run = read_run(tmp)
        summary = run.summary
        fields = {t: run.field("u", time=t) for t in
                  {t for n, t in zip(names, times) if n in observables}}
    y = np.empty(len(names))
    for i, (name, t) in enumerate(zip(names, times)):
        if name in observables:
            measure, z = observables[name]
            y[i] = MEASURE[measure](plan.mesh, fields[t], z)
        else:
            y[i] = summary_value(summary, name, t)
    return y


class SceneObjective(Objective):
    """The negative log-likelihood of a calibration file's measurements (module docstring);
    ``runs`` counts the scene runs made. Use as a context manager, or ``close()`` it, to stop
    the Dask cluster it starts on first use."""

    parallel_inside = True

    def __init__(self, path: str | Path, *, workers: int | None = None,
                 scheduler: str | None = None, log=sys.stderr):
        self.path, self.workers, self.scheduler, self.log = Path(path), workers, scheduler, log
        self.calibration: Calibration = read_calibration(path)
        self.estimated = self.calibration.estimated
        self.runs = 0
        self._cache: OrderedDict = OrderedDict()
        self._executor = None

    def __enter__(self) -> "SceneObjective":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    def __reduce__(self):
        return _rebuild, (str(self.path), self.workers, self.scheduler)

    def __deepcopy__(self, memo) -> "SceneObjective":
        """Itself: its state is a cache of a pure function and its Dask cluster, which a copy
        (pyPESTO copies the problem of each start) shares rather than starting its own."""
        return self

    def settings(self, x) -> dict:
        """The scene settings (key -> TOML text) of x [n] on scale."""
        linear = self.estimated.linear(x)
        return {**self.calibration.settings,
                **{k: repr(float(v)) for k, v in zip(self.estimated.names, linear)}}

    def simulate(self, points) -> list:
        """The simulations y [m] at each point x [n] (None where the run failed), the runs
        not cached yet as parallel Dask tasks."""
        from netdsl.executor import Executor

        keys = [tuple(float(v) for v in x) for x in points]
        missing = [k for k in dict.fromkeys(keys) if k not in self._cache]
        if missing:
            if self._executor is None:
                self._executor = Executor(self.workers, self.scheduler, log=self.log)
            cal, data = self.calibration, self.calibration.measurements
            tasks = {k: (cal.scene, self.settings(k), cal.observables, data.observable,
                         tuple(data.time)) for k in missing}
            for k, y, error in self._executor.run(scene_run, tasks):
                self.runs += 1
                if error is not None and self.log is not None:
                    at = ", ".join(f"{n}={v:.6g}" for n, v in
                                   zip(self.estimated.names, self.estimated.linear(k)))
                    print(f"scene run failed ({at}): {error}", file=self.log)
                self._cache[k] = None if error is not None else np.asarray(y)
            while len(self._cache) > CACHE_SIZE:
                self._cache.popitem(last=False)
        return [self._cache.get(k) for k in keys]

    def likelihood(self, y: np.ndarray):
        """(nllh [m], d nllh / dy [m], weighted residual [m]) of the simulations y [m]."""
        data = self.calibration.measurements
        out = np.zeros((3, len(y)))
        kinds = np.array([f"{t} {d}" for t, d in zip(data.transformation, data.distribution)])
        for kind in dict.fromkeys(kinds):
            rows = kinds == kind
            t = terms(y[rows], data.value[rows], data.sigma[rows], *kind.split())
            out[:, rows] = t.nllh, t.d_simulation, t.residual
        return out

    def stencil(self, x) -> tuple[list, list]:
        """The points of one difference quotient around x [n] (x first) and, per parameter,
        its offsets on scale (module docstring; one-sided at a bound)."""
        est, cal = self.estimated, self.calibration
        x = np.asarray(x, dtype=np.float64)
        delta = cal.step
        h = np.array([delta if s == "log" else delta / math.log(10.0) if s == "log10"
                      else delta * (abs(v) or (hi - lo))
                      for v, s, lo, hi in zip(x, est.scales, est.lower, est.upper)])
        points, offsets = [x], []
        for j in range(len(x)):
            up, down = x[j] + h[j] <= est.upper[j], x[j] - h[j] >= est.lower[j]
            if cal.gradient == "central" and up and down:
                steps = [h[j], -h[j]]
            else:
                steps = [h[j] if up or not down else -h[j]]
            offsets.append(steps)
            for s in steps:
                p = x.copy()
                p[j] += s
                points.append(p)
        return points, offsets

    def derivative(self, x, of) -> np.ndarray | None:
        """d of(y) / dx [k, n] by the differences of the stencil (None if a run failed)."""
        points, offsets = self.stencil(x)
        ys = self.simulate(points)
        if any(y is None for y in ys):
            return None
        values = [of(y) for y in ys]
        columns, i = [], 1
        for steps in offsets:
            if len(steps) == 2:
                columns.append((values[i] - values[i + 1]) / (2.0 * steps[0]))
            else:
                columns.append((values[i] - values[0]) / steps[0])
            i += len(steps)
        return np.column_stack(columns)

    def __call__(self, x) -> float:
        y = self.simulate([x])[0]
        return math.inf if y is None else float(self.likelihood(y)[0].sum())

    def value_and_gradient(self, x) -> tuple[float, np.ndarray]:
        """The value and gradient, the runs at x and of the stencil submitted together."""
        D = self.derivative(x, lambda y: y)
        f = self(x)
        if not math.isfinite(f) or D is None:
            return f, np.full(len(self.estimated.names), math.nan)
        return f, self.likelihood(self.simulate([x])[0])[1] @ D

    def fisher(self, x) -> np.ndarray | None:
        J = self.derivative(x, lambda y: self.likelihood(y)[2])
        return None if J is None else J.T @ J

    def llh_chi2(self, x) -> tuple[float, float]:
        y = self.simulate([x])[0]
        if y is None:
            return -math.inf, math.inf
        nllh, _, r = self.likelihood(y)
        return float(-nllh.sum()), float((r ** 2).sum())

    def simulation_table(self, x):
        """The measurement table (numbers as numbers; simulationConditionId the scene's
        name where it has none) with a ``simulation`` column beside ``measurement``."""
        y = self.simulate([x])[0]
        data = self.calibration.measurements
        table = data.table.copy()
        table["time"], table["measurement"] = data.time, data.value
        table["noiseParameters"] = data.sigma
        if "simulationConditionId" not in table.columns:
            table.insert(1, "simulationConditionId", Path(self.calibration.scene).stem)
        table.insert(table.columns.get_loc("measurement") + 1, "simulation",
                     np.full(len(table), math.nan) if y is None else y)
        return table


def _rebuild(path: str, workers, scheduler) -> SceneObjective:
    return SceneObjective(path, workers=workers, scheduler=scheduler)


def load_objective(path: str | Path, *, workers: int | None = None,
                   scheduler: str | None = None) -> SceneObjective:
    """The objective of a calibration file (docs/guide/scene-calibration.md), every key
    checked on load (a NetdslError naming the file and key); its runs are Dask tasks on
    ``workers`` local processes or the cluster at ``scheduler``."""
    return SceneObjective(path, workers=workers, scheduler=scheduler)
