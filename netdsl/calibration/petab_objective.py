"""The objective of a PEtab problem: the negative log-likelihood of its measurements (plus
the negative log-priors) with the exact gradient.

Per simulation, with x_lin the estimated parameters on the linear scale and p = p(x_lin)
the model parameters of the condition (an entry of p is a constant or one x_lin[k], so
R = dp/dx_lin is a 0/1 matrix):

- the initial state c0 and its sensitivity dc0/dx come from the model's initial values
  (sympy expressions of p) or the condition's overrides, or, after a pre-equilibration, from
  the steady state and its sensitivities (``steady_state_sensitivities``), the species the
  simulation condition sets being reinitialised;
- the forward sensitivities S = dc/dθ along the directions θ ⊂ p are integrated with the
  compiled system (``integrate_sensitivities``) and dc/dx = S C; C is R restricted to θ,
  or, when a pre-equilibration maps an estimated parameter differently from its simulation
  condition, θ also holds one ``petab_init_`` column per species (zero forcing, unit initial
  sensitivity) and C their rows dc0/dx;
- the observable h(c, p, t, q) and noise σ(c, p, t, q) are differentiated by the chain rule
  (∂h/∂c S C + ∂h/∂p R + ∂h/∂q dq/dx), the noise model by ``likelihood.terms``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from netdsl.calibration import likelihood
from netdsl.calibration.objective import Objective
from netdsl.calibration.petab_build import build
from netdsl.calibration.petab_mapping import Block, Sourced
from netdsl.calibration.scales import linear_derivative, to_linear
from netdsl.errors import NetdslError, SolverError


@dataclass
class Evaluation:
    """nllh and chi2 (floats), simulations [n_measurements] (table order), and where asked
    the gradient of the nllh [nx] and the Gauss-Newton FIM [nx, nx], both in x_lin."""

    nllh: float
    chi2: float
    simulations: np.ndarray
    gradient: np.ndarray | None = None
    fim: np.ndarray | None = None


def _q_derivative(partial: np.ndarray, q: Sourced, slot: int, nx: int) -> np.ndarray:
    """d/dx_lin [n, nx] of a formula through q symbol ``slot`` (partial [n])."""
    out = np.zeros((partial.size, nx))
    rows = np.nonzero(q.index[:, slot] >= 0)[0]
    np.add.at(out, (rows, q.index[rows, slot]), partial[rows])
    return out


def _total(values, partials, k: int, dc_dx, R, q: Sourced, nx: int) -> np.ndarray:
    """d (formula k) / d x_lin [n, nx] by the chain rule."""
    n = values.shape[1]
    out = np.zeros((n, nx))
    for (kind, i), d in partials.items():
        if kind == "c":
            out += d[k][:, None] * dc_dx[:, i, :]
        elif kind == "p":
            out += d[k][:, None] * R[i][None, :]
        else:
            out += _q_derivative(d[k], q, i, nx)
    return out


class PetabObjective(Objective):
    """The negative log-posterior of a PEtab problem (``load_objective``)."""

    def __init__(self, path, *, rtol: float = 1e-8, atol: float = 1e-10):
        self.path, self.rtol, self.atol = str(path), rtol, atol
        built = build(path, rtol=rtol, atol=atol)
        self.problem, self.observables = built.problem, built.observables
        self.conditions, self.priors = built.conditions, built.priors
        self.simulator, self.estimated = built.simulator, built.estimated
        self.nx = len(self.estimated.names)
        self.laplace = any(o.distribution == "laplace" for o in self.observables)
        self.n_measurements = len(self.problem.petab.measurement_df)

    def __reduce__(self):
        return rebuild, (self.path, self.rtol, self.atol)

    def __deepcopy__(self, memo):
        """Itself: an evaluation changes nothing but a cache of the last x's
        pre-equilibrations (pyPESTO deep-copies its problems; a rebuild costs a load)."""
        return self

    def evaluate(self, x, *, grad: bool = False, fim: bool = False) -> Evaluation:
        """The likelihood part at x [nx] (on scale); a SolverError where a simulation
        fails."""
        x_lin = to_linear(x, self.estimated.scales)
        nx = self.nx
        out = Evaluation(0.0, 0.0, np.full(self.n_measurements, np.nan),
                         np.zeros(nx) if grad else None, np.zeros((nx, nx)) if fim else None)
        for cond in self.conditions:
            times, c, dc = self.simulator.run(cond, x_lin, grad or fim)
            p = cond.p_sim.values(x_lin)
            R = cond.p_sim.matrix(nx)
            for block in cond.blocks:
                at = np.searchsorted(times, block.times)
                self._block(out, block, c[at], None if dc is None else dc[at], p, R, x_lin)
        return out

    def _block(self, out: Evaluation, block: Block, c, dc, p, R, x_lin) -> None:
        obs = self.observables[block.observable]
        n = len(block.rows)
        q = block.q.values(x_lin) if block.q.const.size else np.zeros((n, 0))
        t = np.where(np.isfinite(block.times), block.times, np.inf)
        values, partials = obs.formula.evaluate(c, np.broadcast_to(p, (n, p.size)), t, q)
        y, sigma = values
        out.simulations[block.rows] = y
        bad = (sigma <= 0) | ~np.isfinite(sigma) | ~np.isfinite(y)
        if obs.transformation != "lin":
            bad |= y <= 0
        if np.any(bad):
            raise self._bad_value(obs, block, y, sigma, int(np.argmax(bad)))
        terms = likelihood.terms(y, block.measurements, sigma, obs.transformation,
                                 obs.distribution)
        out.nllh += float(np.sum(terms.nllh))
        out.chi2 += float(np.sum(terms.residual ** 2))
        if out.gradient is None and out.fim is None:
            return
        dy = _total(values, partials, 0, dc, R, block.q, self.nx)
        ds = _total(values, partials, 1, dc, R, block.q, self.nx)
        if out.gradient is not None:
            out.gradient += terms.d_simulation @ dy + terms.d_sigma @ ds
        if out.fim is not None:
            dz = {"lin": 1.0 / sigma, "log": 1.0 / (y * sigma),
                  "log10": 1.0 / (y * np.log(10.0) * sigma)}[obs.transformation]
            Jr, Js = dy * dz[:, None], ds * (np.sqrt(2.0) / sigma)[:, None]
            out.fim += Jr.T @ Jr + Js.T @ Js

    def _bad_value(self, obs, block: Block, y, sigma, i: int) -> SolverError:
        """The error of a simulation or noise value the noise model cannot take (row i)."""
        from netdsl.calibration.petab_mapping import where
        file, line = where(self.problem, int(block.rows[i]))
        what = (f"noise {sigma[i]:g}" if not (sigma[i] > 0 and np.isfinite(sigma[i])) else
                f"simulation {y[i]:g}")
        need = "positive" if obs.transformation != "lin" or "noise" in what else "finite"
        at = f"{file}:{line}" if line else f"{file}: measurement row {block.rows[i] + 1}"
        return SolverError(f"{at}: error: observable '{obs.id}' at time {block.times[i]:g}: "
                           f"{what} is not {need}"
                           + (f" (a {obs.transformation} transformation)"
                              if obs.transformation != "lin" and "simulation" in what else ""))

    def value_and_gradient(self, x) -> tuple[float, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        try:
            e = self.evaluate(x, grad=True)
        except NetdslError:             # no simulation at x (a failed solve, bad Hill values)
            return np.inf, np.full(self.nx, np.nan)
        prior, prior_grad, _ = self.priors(x)
        return (e.nllh + prior,
                e.gradient * linear_derivative(x, self.estimated.scales) + prior_grad)

    def __call__(self, x) -> float:
        try:
            e = self.evaluate(np.asarray(x, dtype=np.float64))
        except NetdslError:
            return np.inf
        return e.nllh + self.priors(np.asarray(x, dtype=np.float64))[0]

    def fisher(self, x) -> np.ndarray | None:
        if self.laplace:
            return None
        x = np.asarray(x, dtype=np.float64)
        try:
            e = self.evaluate(x, fim=True)
        except NetdslError:             # no simulation at x: as the gradient there, NaN
            return np.full((self.nx, self.nx), np.nan)
        d = linear_derivative(x, self.estimated.scales)
        return d[:, None] * e.fim * d[None, :] + self.priors(x)[2]

    def llh_chi2(self, x) -> tuple[float, float]:
        e = self.evaluate(np.asarray(x, dtype=np.float64))
        return -e.nllh, e.chi2

    def simulation_table(self, x):
        """PEtab's simulation table at x, with the ``measurement`` column kept beside
        ``simulation`` (for the plots of a fit; ``simulate_problem`` writes it without)."""
        e = self.evaluate(np.asarray(x, dtype=np.float64))
        table = self.problem.petab.measurement_df.reset_index(drop=True).copy()
        table.insert(list(table.columns).index("measurement") + 1, "simulation",
                     e.simulations)
        return table


def rebuild(path: str, rtol: float, atol: float) -> PetabObjective:
    """The objective again from its problem file and options (unpickling)."""
    return PetabObjective(path, rtol=rtol, atol=atol)
