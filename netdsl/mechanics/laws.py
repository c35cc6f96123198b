"""Strain-energy laws as text: the built-in menu and user energies, parsed and checked.

A law is a strain energy W per unit intermediate volume (MPa) written in netdsl's expression
syntax in the invariants of Ce = FeᵀFe and named parameters:

  I1 = tr Ce,  I2 = ½ (I1² − tr Ce²),  J = det Fe,  I4 = a·Ce a,  I5 = a·Ce² a,
  I6 = b·Ce b,  I7 = b·Ce² b,  I8 = a·Ce b,

and the isochoric invariants of C̄e = J^(−2/3) Ce: I1bar = J^(−2/3) I1, I2bar = J^(−4/3) I2,
I4bar = J^(−2/3) I4, I5bar = J^(−4/3) I5, I6bar = J^(−2/3) I6, I7bar = J^(−4/3) I7,
I8bar = J^(−2/3) I8. A law may give a separate volumetric energy U(J) (`volumetric`); the
energy W is then `energy` + U, and the mixed formulation evaluates U at each element's mean J.
a and b the unit directions of two fibre families in the intermediate configuration,
a = Fg a0/|Fg a0| and b = Fg b0/|Fg b0| for a0, b0 fields of the reference coordinates
(`netdsl.mechanics.directions`): growth carries the fibres with it. Stress and
tangent are never written here: `netdsl.mechanics.material` differentiates W with sympy and
prints it for scikit-fem (numba), `netdsl.codegen.ufl_law` prints W for DOLFINx (UFL).

Built-in models (docs/theory.md §2.3):
- neo-hookean (today's law): c1 (I1 − 3) − 2 c1 ln J + K/2 (ln J)²
- mooney-rivlin: c1 (I1 − 3) + c2 (I2 − 3) − 2 (c1 + 2 c2) ln J + K/2 (ln J)²
- holzapfel-gasser-ogden: the neo-Hookean matrix plus two fibre families
  k1/(2 k2) Σ_{i=4,6} H(E_i) [exp(k2 E_i²) − 1],  E_i = κ (I1 − 3) + (1 − 3κ)(I_i − 1),
  with H the Heaviside step (fibres bear load in tension only; W is C¹ across the switch, its
  derivative is taken through H, so the tangent is the exact one on each side).
A law is checked on load: every name must be an invariant or a parameter of the table; W and
its first derivatives must vanish at F = I (zero energy, stress-free) and its second
derivatives there must be finite.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import sympy as sp

from netdsl.errors import ModelError, NetdslError, SceneError

ISOCHORIC = ("I1bar", "I2bar", "I4bar", "I5bar", "I6bar", "I7bar", "I8bar")
INVARIANTS = ("I1", "I2", "J", "I4", "I5", "I6", "I7", "I8") + ISOCHORIC
# which fibre directions an invariant reads
FIBRE_INVARIANTS = {"I4": "a", "I5": "a", "I6": "b", "I7": "b", "I8": "ab",
                    "I4bar": "a", "I5bar": "a", "I6bar": "b", "I7bar": "b", "I8bar": "ab"}
# (power of J, the invariant of Ce) of each isochoric invariant: I1bar = J^(-2/3) I1, ...
ISOCHORIC_OF = {"I1bar": (-2 / 3, "I1"), "I2bar": (-4 / 3, "I2"), "I4bar": (-2 / 3, "I4"),
                "I5bar": (-4 / 3, "I5"), "I6bar": (-2 / 3, "I6"), "I7bar": (-4 / 3, "I7"),
                "I8bar": (-2 / 3, "I8")}

_HGO_FIBRE = ("k1/(2*k2)*(step({E})*(exp(k2*({E})^2) - 1))")
_E4 = "kappa*(I1 - 3) + (1 - 3*kappa)*(I4 - 1)"
_E6 = "kappa*(I1 - 3) + (1 - 3*kappa)*(I6 - 1)"
BUILTIN = {
    "neo-hookean": ("c1*(I1 - 3) - 2*c1*log(J) + K/2*log(J)^2",
                    {"c1": 1.6667, "K": 1.0}),
    "mooney-rivlin": ("c1*(I1 - 3) + c2*(I2 - 3) - 2*(c1 + 2*c2)*log(J) + K/2*log(J)^2",
                      {"c1": 1.6667, "c2": 0.0, "K": 1.0}),
    "holzapfel-gasser-ogden": (
        "c1*(I1 - 3) - 2*c1*log(J) + K/2*log(J)^2 + "
        + _HGO_FIBRE.format(E=_E4) + " + " + _HGO_FIBRE.format(E=_E6),
        {"c1": 1.6667, "K": 1.0, "k1": 2.3632, "k2": 0.8393, "kappa": 0.0}),
}
DEFAULT_MODEL = "neo-hookean"
# keys of a [material] table that are not parameters
RESERVED = ("model", "energy", "volumetric", "formulation", "a0", "b0", "prestretch",
            "prestretch_direction")


@dataclass(frozen=True)
class Law:
    """One strain energy: its text, parameter names (kernel order) and values.

    `source` determines the generated code (not the values, which are kernel arguments).
    `volumetric` is the text of a separate volumetric energy U(J) ("" for none).
    """

    model: str                       # a BUILTIN name, or "energy" for a user energy
    energy: str
    params: tuple[str, ...]
    values: tuple[float, ...]
    volumetric: str = ""

    @property
    def source(self) -> str:
        return f"{self.energy}\n{self.volumetric}\n{','.join(self.params)}"

    @property
    def expression(self) -> sp.Expr:
        """The `energy` part of W as a sympy expression of the invariant and parameter symbols
        of `symbols()` (without the volumetric part)."""
        return _energy(self.energy, self.params)

    @property
    def volumetric_expression(self) -> sp.Expr:
        """U(J) as a sympy expression of the symbol J of `symbols()` and the parameters (0 when
        the law has no separate volumetric part)."""
        return _energy(self.volumetric, self.params) if self.volumetric else sp.Integer(0)

    @property
    def total_expression(self) -> sp.Expr:
        """W = energy + U(J): the pointwise strain energy (MPa)."""
        return self.expression + self.volumetric_expression

    @property
    def fibres(self) -> tuple[bool, bool]:
        """(uses a, uses b): which fibre directions the energy reads."""
        reads = "".join(FIBRE_INVARIANTS.get(s.name, "")
                        for s in self.total_expression.free_symbols)
        return ("a" in reads, "b" in reads)

    def parameter(self, name: str) -> float:
        return self.values[self.params.index(name)]

    @property
    def energy_part(self) -> "Law":
        """The law of the `energy` part alone (the same parameters, no volumetric part): the
        pointwise energy of the mixed formulation."""
        return Law(self.model, self.energy, self.params, self.values)

    def mixed_problem(self) -> str | None:
        """Why this law cannot take the mixed formulation, or None: it needs a volumetric
        part U(J), and an `energy` that does not read J (its volume change is U's alone)."""
        if not self.volumetric:
            return "the mixed formulation needs a volumetric part U(J) (material.volumetric)"
        if symbols(self.params)[0]["J"] in self.expression.free_symbols:
            return ("the energy of a mixed law must not read J: write its volume change in "
                    "material.volumetric and the rest in the isochoric invariants (I1bar, ...)")
        return None


def symbols(params) -> tuple[dict[str, sp.Symbol], dict[str, sp.Symbol]]:
    """Symbols of the invariants (I1, ..., J: positive/real) and of the parameters (c1, K
    positive as in the neo-Hookean of material.py, others real)."""
    inv = {n: sp.Symbol(n, positive=True) if n in ("I1", "J", "I1bar")
           else sp.Symbol(n, real=True)
           for n in INVARIANTS}
    par = {n: sp.Symbol(n, positive=True) if n in ("c1", "K") else sp.Symbol(n, real=True)
           for n in params}
    return inv, par


@functools.lru_cache(maxsize=None)
def _energy(text: str, params: tuple[str, ...]) -> sp.Expr:
    from netdsl.language.expressions import parse_expression
    inv, par = symbols(params)
    expr = parse_expression(text)
    return expr.xreplace({s: inv.get(s.name, par.get(s.name, s)) for s in expr.free_symbols})


def neo_hookean(c1: float = 1.6667, K: float = 1.0) -> Law:
    """Today's law with given constants (MPa)."""
    return Law(DEFAULT_MODEL, BUILTIN[DEFAULT_MODEL][0], ("c1", "K"), (float(c1), float(K)))


def builtin(model: str, **values: float) -> Law:
    """A built-in model with its default parameters overridden by `values`."""
    text, defaults = BUILTIN[model]
    unknown = set(values) - set(defaults)
    if unknown:
        raise NetdslError(f"model {model!r} has no parameter(s) {', '.join(sorted(unknown))}")
    merged = {**defaults, **values}
    return Law(model, text, tuple(defaults), tuple(float(merged[k]) for k in defaults))


def user_energy(energy: str, **values: float) -> Law:
    """A user energy with its parameters (checked like a scene's: `make_law`)."""
    return make_law({"energy": energy, **values})


def make_law(table: dict, *, file: str | None = None, prefix: str = "material") -> Law:
    """The law of a [material] table (model or energy, an optional volumetric U(J), and numeric
    parameters), checked. Raises SceneError naming the key (and the column inside an
    expression)."""
    def fail(key, message):
        raise SceneError(message, file=file, key=f"{prefix}.{key}" if key else prefix)

    numbers = {k: v for k, v in table.items() if k not in RESERVED and v is not None}
    for k, v in numbers.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            fail(k, f"a parameter must be a finite number, got {v!r}")
    model, energy = table.get("model"), table.get("energy")
    volumetric = table.get("volumetric") or ""
    if model is not None and energy is not None:
        fail("energy", "give either model or energy, not both")
    if energy is None:
        model = model or DEFAULT_MODEL
        if model not in BUILTIN:
            fail("model", f"unknown model {model!r} (one of {', '.join(BUILTIN)}, or write "
                          "energy = \"...\")")
        if volumetric:
            fail("volumetric", f"the built-in model {model!r} has its own volumetric part; "
                               "give energy = \"...\" with the volumetric one")
        text, defaults = BUILTIN[model]
        unknown = sorted(set(numbers) - set(defaults))
        if unknown:
            fail(unknown[0], f"model {model!r} has no parameter {unknown[0]!r} (its "
                             f"parameters: {', '.join(defaults)})")
        merged = {**defaults, **numbers}
        params = tuple(defaults)
    else:
        text, model, merged = energy, "energy", dict(numbers)
        clash = sorted(set(merged) & set(INVARIANTS))
        if clash:
            fail(clash[0], f"{clash[0]!r} is an invariant, not a parameter name")
        names = _names_read(fail, "energy", text, INVARIANTS, merged)
        if volumetric:
            names |= _names_read(fail, "volumetric", volumetric, ("J",), merged)
        params = tuple(sorted(n for n in merged if n in names))
    law = Law(model, text, params, tuple(float(merged[k]) for k in params), volumetric)
    reason = check_reference_state(law)
    if reason:
        fail("energy" if model == "energy" else "model", reason)
    return law


def _names_read(fail, key: str, text, invariants, params: dict) -> set[str]:
    """The names an energy text reads, each an invariant of `invariants` or a parameter."""
    if not isinstance(text, str) or not text.strip():
        fail(key, "expected a strain-energy expression")
    from netdsl.language.expressions import parse_expression
    try:
        expr = parse_expression(text)
    except ModelError as err:
        column = max((err.column or 17) - len("param __value = "), 1)
        fail(key, f"column {column}: {err.message}")
    names = {s.name for s in expr.free_symbols}
    undefined = sorted(names - set(invariants) - set(params))
    if undefined:
        fail(key, f"undefined name(s) {', '.join(map(repr, undefined))} (invariants: "
                  f"{', '.join(invariants)}; parameters given in the table: "
                  f"{', '.join(params) or 'none'})")
    return names


def reference_derivatives(law: Law, cos_ab: float):
    """W, dW/dI (dict) and d²W/dI² (dict of pairs) at F = I (I1 = I2 = 3, J = I4 = I5 = I6 =
    I7 = 1, I8 = cos_ab, the same for the isochoric ones) for the law's parameter values, as
    complex numbers."""
    inv, par = symbols(law.params)
    W = law.total_expression
    at = {inv[n]: 3 for n in ("I1", "I2", "I1bar", "I2bar")}
    at.update({inv[n]: 1 for n in ("J", "I4", "I5", "I6", "I7", "I4bar", "I5bar", "I6bar",
                                   "I7bar")})
    at.update({inv["I8"]: sp.Float(cos_ab), inv["I8bar"]: sp.Float(cos_ab)})
    at.update({par[n]: sp.Float(v) for n, v in zip(law.params, law.values)})
    names = [n for n in INVARIANTS if inv[n] in W.free_symbols]
    d1 = {n: sp.diff(W, inv[n]) for n in names}
    value = lambda e: complex(sp.N(e.xreplace(at)))  # noqa: E731
    w0 = value(W)
    g = {n: value(d) for n, d in d1.items()}
    h = {(m, n): value(sp.diff(d1[m], inv[n])) for m in names for n in names}
    return w0, g, h


def check_reference_state(law: Law) -> str | None:
    """Why the law is not an admissible strain energy at F = I, or None.

    Checked for fibres a = e1 and b at 58° from it (the ±29° helix; I8 = a·b)."""
    import numpy as np
    cos_ab = math.cos(math.radians(58.0))
    try:
        w0, g, h = reference_derivatives(law, cos_ab)
    except (TypeError, ValueError, ZeroDivisionError) as err:
        return f"the energy cannot be evaluated at F = I: {err}"
    numbers = [w0, *g.values(), *h.values()]
    if not all(math.isfinite(z.real) and math.isfinite(z.imag) and abs(z.imag) < 1e-12
               for z in numbers):
        return ("the energy is not differentiable at F = I (a first or second derivative is "
                "not a finite real number there)")
    scale = max([1.0] + [abs(v) for v in law.values])
    if abs(w0.real) > 1e-10 * scale:
        return f"the energy is not zero at F = I (W(I) = {w0.real:.6g} MPa)"
    a = np.array([1.0, 0.0, 0.0])
    b = np.array([cos_ab, math.sin(math.radians(58.0)), 0.0])
    dI = {"I1": 2 * np.eye(3), "I2": 4 * np.eye(3), "J": np.eye(3), "I4": 2 * np.outer(a, a),
          "I5": 4 * np.outer(a, a), "I6": 2 * np.outer(b, b), "I7": 4 * np.outer(b, b),
          "I8": np.outer(a, b) + np.outer(b, a)}
    values = {"I1": 3.0, "I2": 3.0, "I4": 1.0, "I5": 1.0, "I6": 1.0, "I7": 1.0, "I8": cos_ab}
    for name, (power, of) in ISOCHORIC_OF.items():     # d(J^k I)/dF = J^k (dI + k I dJ) at I
        dI[name] = dI[of] + power * values[of] * np.eye(3)
    P = sum((g[n].real * dI[n] for n in g), np.zeros((3, 3)))
    if np.abs(P).max() > 1e-10 * scale:
        return (f"the energy is not stress-free at F = I (|P| = {np.abs(P).max():.6g} MPa "
                "there; the first derivatives must cancel)")
    return None
