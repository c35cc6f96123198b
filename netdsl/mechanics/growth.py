"""Growth laws (docs/theory.md §3): how the growth stretch theta follows the driving species.

Every law implements `GrowthLawProtocol`: theta' = rate(theta) per unit of the law's own
integration variable s over a step (`span`, Δs), ∂rate/∂theta (`jacobian`), and one update
rule per step (`advance`, written once for every law):
- explicit:    theta1 = theta0 + Δs rate(theta0)
- implicit:    theta1 = theta0 + Δs rate(theta1), Newton (`_newton`)
- trapezoidal: theta1 = theta0 + Δs (rate(theta0) + rate(theta1))/2, Newton: second order,
  used by time.scheme = "trbdf2" (laws with `second_order`).

The band-pass law `GrowthLaw`: s = g c_s (theta grows with the change of c_s, gain g) and
rate = k(theta) = k_min + k_max [S((theta - theta_a)/gamma) - S((theta + theta_a)/gamma)],
S(x) = 1/(1 + exp(-x)) (k ~ 1 for theta_a < theta < -theta_a with theta_a < 0); k and
dk/dtheta come from one sympy expression. A law written in the scene (`ExpressionGrowthLaw`):
s = t and rate = f(theta, c, dc, tr_sigma, J). Arrays are per vertex [nv].
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np
import sympy as sp

from netdsl.errors import SolverError

#: Newton of the implicit and trapezoidal updates: iterations and the residual tolerance
NEWTON_ITERATIONS = 50
NEWTON_TOLERANCE = 1e-13

NOT_SECOND_ORDER = ("growth.law is not available with time.scheme = 'trbdf2' yet; use "
                    "time.scheme = 'euler'")


@dataclass(frozen=True)
class Drive:
    """What drives theta over one step, per vertex: dc [nv] the change of the driving species,
    dt (year), c [nv] its value at the step's end, tr_sigma [nv] (MPa) and J [nv] of the latest
    mechanics (0 and 1 without)."""

    dc: np.ndarray
    dt: float
    c: np.ndarray
    tr_sigma: np.ndarray
    J: np.ndarray

    @classmethod
    def over_step(cls, theta: np.ndarray, dc: np.ndarray, dt: float = 1.0, c=None,
                  fields: dict | None = None) -> Drive:
        zeros = np.zeros_like(theta)
        fields = fields or {}
        return cls(dc, dt, zeros if c is None else np.asarray(c, float),
                   np.asarray(fields.get("tr_sigma", zeros), float),
                   np.asarray(fields.get("J", np.ones_like(theta)), float))


class GrowthLawProtocol(Protocol):
    """What the driver needs of a growth law."""

    species: str               # the driving species
    gain: float                # phi = gain dc/dt (the phi output field)
    update: str                # the rule of first-order steps: "explicit" | "implicit"
    second_order: bool         # has the trapezoidal rule (time.scheme = "trbdf2")

    @property
    def reads_mechanics(self) -> bool:
        """True when the law reads tr_sigma or J (mechanics is then solved every step)."""

    def span(self, drive: Drive) -> np.ndarray:
        """Δs over the step: the change of the law's integration variable [nv]."""

    def rate(self, theta: np.ndarray, drive: Drive) -> np.ndarray:
        """dtheta/ds at theta [nv]."""

    def jacobian(self, theta: np.ndarray, drive: Drive) -> np.ndarray:
        """∂rate/∂theta at theta [nv]."""

    def k(self, theta: np.ndarray) -> np.ndarray:
        """The band-pass limiter (the k_theta output field; 1 without one)."""

    def advance(self, theta, dc, *, dt: float = 1.0, c=None, fields: dict | None = None,
                rule: str | None = None) -> np.ndarray:
        """theta at the step's end (`advance_theta`)."""


class SecondOrderGrowthLaw(GrowthLawProtocol, Protocol):
    """A law with the trapezoidal rule (`second_order` True), as time.scheme = "trbdf2" needs."""

    def d_theta_dc(self, theta: np.ndarray) -> np.ndarray:
        """∂theta1/∂c1 of the trapezoidal rule at theta1, to first order [nv]."""


def advance_theta(law: GrowthLawProtocol, theta: np.ndarray, dc: np.ndarray, *,
                  dt: float = 1.0, c=None, fields: dict | None = None,
                  rule: str | None = None) -> np.ndarray:
    """theta [nv] at the end of a step of dt (year) from theta [nv] by `rule` (the law's own
    `update` by default, or "trapezoidal"), for the change dc [nv] of the driving species, its
    end value c and the mechanics fields {"tr_sigma", "J"} (None: 0 and 1)."""
    rule = rule or law.update
    if rule == "trapezoidal" and not law.second_order:
        raise SolverError(NOT_SECOND_ORDER)
    theta = np.asarray(theta, float)
    drive = Drive.over_step(theta, dc, dt, c, fields)
    span = law.span(drive)
    r0 = law.rate(theta, drive)
    new = theta + r0 * span
    if rule == "implicit":
        return _newton(theta, new, lambda x: law.rate(x, drive) * span,
                       lambda x: law.jacobian(x, drive) * span, rule)
    if rule == "trapezoidal":
        return _newton(theta, new, lambda x: 0.5 * (r0 + law.rate(x, drive)) * span,
                       lambda x: 0.5 * law.jacobian(x, drive) * span, rule)
    return new


def _newton(theta, guess, increment, slope, rule: str) -> np.ndarray:
    """The theta1 solving theta1 = theta + increment(theta1), by Newton from `guess` with
    d increment/d theta1 = slope(theta1)."""
    new = guess
    for _ in range(NEWTON_ITERATIONS):
        residual = new - theta - increment(new)
        new = new - residual / (1.0 - slope(new))
        if np.max(np.abs(residual), initial=0.0) < NEWTON_TOLERANCE:
            return new
    raise SolverError(f"{rule} growth update did not converge")


@lru_cache(maxsize=1)
def _band_pass():
    th, kmin, kmax, ta, g = sp.symbols("theta k_min k_max theta_a gamma")
    S = lambda x: 1 / (1 + sp.exp(-x))  # noqa: E731
    k = kmin + kmax * (S((th - ta) / g) - S((th + ta) / g))
    args = (th, kmin, kmax, ta, g)
    return sp.lambdify(args, k, "numpy"), sp.lambdify(args, sp.diff(k, th), "numpy")


@dataclass(frozen=True)
class GrowthLaw:
    """The band-pass law: theta' = k(theta) g dc_s/dt (s = g c_s)."""

    species: str
    gain: float = 1.0
    k_min: float = 0.0
    k_max: float = 1.0
    theta_a: float = -3.0
    gamma: float = 0.3
    update: str = "explicit"

    second_order = True
    reads_mechanics = False

    def k(self, theta: np.ndarray) -> np.ndarray:
        return _band_pass()[0](theta, self.k_min, self.k_max, self.theta_a, self.gamma)

    def dk(self, theta: np.ndarray) -> np.ndarray:
        return _band_pass()[1](theta, self.k_min, self.k_max, self.theta_a, self.gamma)

    def span(self, drive: Drive) -> np.ndarray:
        return self.gain * drive.dc

    def rate(self, theta: np.ndarray, drive: Drive) -> np.ndarray:
        return self.k(theta)

    def jacobian(self, theta: np.ndarray, drive: Drive) -> np.ndarray:
        return self.dk(theta)

    def d_theta_dc(self, theta: np.ndarray) -> np.ndarray:
        return self.gain * self.k(theta)

    advance = advance_theta


# -- growth laws written in the scene (growth.law) ---------------------------------------------
LAW_INPUTS = ("theta", "dc", "tr_sigma", "J")


@lru_cache(maxsize=None)
def _expression_law(text: str, species: str, params: tuple[str, ...]):
    """(rate, d rate/d theta) as numpy functions of (theta, c, dc, tr_sigma, J, *params)."""
    from netdsl.language.expressions import parse_expression
    expr = parse_expression(text)
    names = ("theta", species, "dc", "tr_sigma", "J") + params
    args = [sp.Symbol(n) for n in names]
    rate = expr.xreplace({s: sp.Symbol(s.name) for s in expr.free_symbols})
    d = sp.diff(rate, sp.Symbol("theta"))
    return sp.lambdify(args, rate, "numpy"), sp.lambdify(args, d, "numpy"), rate


@dataclass(frozen=True)
class ExpressionGrowthLaw:
    """theta' = f(theta, c, dc, tr_sigma, J; parameters) from the scene's growth.law text.

    c is the driving species (by its name in the text), dc its rate over the step (Δc/Δt),
    tr_sigma (MPa) and J the latest mechanics fields at the vertices. Updates per vertex:
    explicit theta1 = theta0 + Δt f(theta0), implicit theta1 = theta0 + Δt f(theta1) by Newton
    with df/dtheta differentiated by sympy. `gain` is 1 (the driving is in the text)."""

    species: str
    text: str
    params: tuple[str, ...] = ()
    values: tuple[float, ...] = ()
    update: str = "explicit"
    gain: float = 1.0

    second_order = False

    @property
    def reads_mechanics(self) -> bool:
        names = {s.name for s in _expression_law(self.text, self.species, self.params)[2]
                 .free_symbols}
        return bool(names & {"tr_sigma", "J"})

    def span(self, drive: Drive) -> float:
        return drive.dt

    def rate(self, theta: np.ndarray, drive: Drive) -> np.ndarray:
        return self._evaluate(0, theta, drive)

    def jacobian(self, theta: np.ndarray, drive: Drive) -> np.ndarray:
        return self._evaluate(1, theta, drive)

    def _evaluate(self, which: int, theta: np.ndarray, drive: Drive) -> np.ndarray:
        """f (which 0) or df/dtheta (1) at theta, with dc the rate of c over the step."""
        f = _expression_law(self.text, self.species, self.params)[which]
        value = f(theta, drive.c, drive.dc / drive.dt, drive.tr_sigma, drive.J, *self.values)
        return np.broadcast_to(value, np.shape(theta))

    def k(self, theta: np.ndarray) -> np.ndarray:
        """No band-pass limiter: the k_theta output field is 1."""
        return np.ones_like(np.asarray(theta, float))

    advance = advance_theta


def expression_growth_law(table: dict, species: list[str], *, file: str | None = None
                          ) -> ExpressionGrowthLaw:
    """The ExpressionGrowthLaw of a [growth] table with a `law` text, checked: every name is
    theta, dc, tr_sigma, J, the driving species or a number of the table (SceneError naming
    growth.law otherwise), and the law and its derivative must be finite at theta = 1."""
    from netdsl.errors import ModelError, SceneError
    from netdsl.language.expressions import parse_expression

    def fail(message):
        raise SceneError(message, file=file, key="growth.law")

    text, name = table["law"], table["species"]
    try:
        expr = parse_expression(text)
    except ModelError as err:
        fail(f"column {max((err.column or 17) - len('param __value = '), 1)}: {err.message}")
    numbers = {k: float(v) for k, v in table.items()
               if isinstance(v, (int, float)) and not isinstance(v, bool)
               and k not in ("gain",)}
    names = {s.name for s in expr.free_symbols}
    allowed = set(LAW_INPUTS) | {name}
    undefined = sorted(names - allowed - set(numbers))
    if undefined:
        other = sorted(set(species) & set(undefined))
        fail(f"undefined name(s) {', '.join(map(repr, undefined))} (the law reads theta, "
             f"{name} (the driving species), dc, tr_sigma, J and the table's numbers"
             + (f"; only the driving species {name!r} is available, not {other[0]!r}"
                if other else "") + ")")
    params = tuple(sorted(n for n in numbers if n in names and n not in allowed))
    law = ExpressionGrowthLaw(name, text, params, tuple(numbers[p] for p in params),
                              table.get("update", "explicit"))
    one = np.ones(1)
    drive = Drive(dc=0.1 * one, dt=1.0, c=0.5 * one, tr_sigma=0.1 * one, J=one)
    try:
        with np.errstate(all="ignore"):
            values = [law.rate(one, drive), law.jacobian(one, drive)]
    except Exception as err:  # noqa: BLE001 - any evaluation failure is the user's law
        fail(f"cannot evaluate the law: {err}")
    if not all(np.all(np.isfinite(np.asarray(v, float))) for v in values):
        fail("the law or its derivative in theta is not finite at theta = 1 (not "
             "differentiable where it is evaluated)")
    return law
