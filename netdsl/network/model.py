"""The network model: species, parameters, fields, mass-action reactions and logic (Hill) rules.

A `Network` can be built from Python or parsed from a `.net` file (`netdsl.language.parser`). It
converts itself to the symbolic `OdeSystem` every printer reads; what it means (docs/theory.md
§4) is written in `netdsl.network.semantics`.

Conventions:
- Mass action: rate = k * prod(c_i ** nu_i); repeated reactants are *not* divided by nu! unless
  the reaction sets ``combinatoric=True`` (then k * prod(c_i ** nu_i / nu_i!)).
- Logic rules (Netflux form): a rule contributes w * L(expr); L(A) = Hill(A), L(!A) = max(1 - Hill(A), 0),
  L(a & b) = L(a) L(b), L(a | b) = L(a) + L(b) - L(a) L(b). Rules with one target combine by that OR;
  the target is produced at kH * (combined). A rule with no left side contributes the constant w.
- Reserved input names: X, Y, Z (reference coordinates, mm), t (year), tr_sigma (MPa), J, theta.
  A network that reads a mechanical one is two-way coupled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

import sympy as sp

from netdsl.errors import NOWHERE, Location, ModelError
from netdsl.language.expressions import parse_expression
from netdsl.network.odesystem import RESERVED, OdeSystem
from netdsl.network.semantics import DEFAULT_HILL, ode_system, suggestion

HILL_OPTIONS = ("n", "EC50", "w")


# Logic expressions of rules: nested tuples ("var", name) | ("not", e) | ("and", a, b) | ("or", a, b)
Logic = tuple


@dataclass
class Species:
    name: str
    init: sp.Expr = sp.Integer(0)
    D: sp.Expr = sp.Integer(0)
    kH: sp.Expr | None = None
    prescribed: sp.Expr | None = None
    loc: Location = NOWHERE


@dataclass
class Reaction:
    """Mass action: sum(nu_r R) -> sum(nu_p P) at k_f (and back at k_r when reversible)."""

    reactants: dict[str, int]
    products: dict[str, int]
    k_forward: sp.Expr
    k_reverse: sp.Expr | None = None
    combinatoric: bool = False
    loc: Location = NOWHERE


@dataclass
class Rule:
    """Logic-based Hill rule ``expr => target``; ``expr`` None means a constant input w."""

    expr: Logic | None
    target: str
    n: sp.Expr | None = None
    EC50: sp.Expr | None = None
    w: sp.Expr | None = None
    loc: Location = NOWHERE


Value = Union[sp.Expr, float, int, str]


def to_expr(value: Value) -> sp.Expr:
    """A number, sympy expression or expression string (the language's syntax) as sympy."""
    if isinstance(value, str):
        return parse_expression(value)
    return sp.sympify(value)


@dataclass
class Network:
    """A reaction network; names map to sympy symbols of the same name."""

    name: str = "network"
    species: dict[str, Species] = field(default_factory=dict)
    params: dict[str, sp.Expr] = field(default_factory=dict)
    fields: dict[str, sp.Expr] = field(default_factory=dict)
    reactions: list[Reaction] = field(default_factory=list)
    rules: list[Rule] = field(default_factory=list)
    defaults: dict[str, sp.Expr] = field(default_factory=dict)
    file: str | None = None
    locations: dict[str, Location] = field(default_factory=dict)

    # ----- building ---------------------------------------------------------------------------
    def _claim(self, name: str, loc: Location) -> None:
        if name in RESERVED:
            raise loc.error(f"'{name}' is a reserved input name ({', '.join(RESERVED)})")
        if name in self.locations:
            first = self.locations[name]
            where = f" (first declared on line {first.line})" if first.line else ""
            raise loc.error(f"duplicate name '{name}'{where}")
        self.locations[name] = loc

    def add_species(self, name: str, *, init: Value = 0, D: Value = 0, kH: Value | None = None,
                    prescribed: Value | None = None, loc: Location = NOWHERE) -> Species:
        self._claim(name, loc)
        s = Species(name, to_expr(init), to_expr(D), None if kH is None else to_expr(kH),
                    None if prescribed is None else to_expr(prescribed), loc)
        self.species[name] = s
        return s

    def add_parameter(self, name: str, value: Value, *, loc: Location = NOWHERE) -> None:
        self._claim(name, loc)
        self.params[name] = to_expr(value)

    def add_field(self, name: str, value: Value, *, loc: Location = NOWHERE) -> None:
        self._claim(name, loc)
        self.fields[name] = to_expr(value)

    def set_defaults(self, loc: Location = NOWHERE, **options: Value) -> None:
        for key, value in options.items():
            if key not in DEFAULT_HILL:
                raise loc.error(f"unknown default '{key}'", hint=f"use {', '.join(DEFAULT_HILL)}")
            self.defaults[key] = to_expr(value)

    def add_reaction(self, reactants: dict[str, int], products: dict[str, int], k_forward: Value,
                     k_reverse: Value | None = None, *, combinatoric: bool = False,
                     loc: Location = NOWHERE) -> Reaction:
        r = Reaction(dict(reactants), dict(products), to_expr(k_forward),
                     None if k_reverse is None else to_expr(k_reverse), combinatoric, loc)
        self.reactions.append(r)
        return r

    def add_rule(self, expr: Logic | None, target: str, *, loc: Location = NOWHERE,
                 **options: Value) -> Rule:
        for key in options:
            if key not in HILL_OPTIONS:
                raise loc.error(f"unknown rule option '{key}'", hint=f"use {', '.join(HILL_OPTIONS)}")
        rule = Rule(expr, target, loc=loc, **{k: to_expr(v) for k, v in options.items()})
        self.rules.append(rule)
        return rule

    # ----- queries ----------------------------------------------------------------------------
    @property
    def solved_species(self) -> list[str]:
        return [n for n, s in self.species.items() if s.prescribed is None]

    @property
    def prescribed_species(self) -> list[str]:
        return [n for n, s in self.species.items() if s.prescribed is not None]

    def tunable_parameters(self) -> dict[str, float]:
        """Parameters whose definition is a plain number (the entries of the p vector)."""
        return {k: float(v) for k, v in self.params.items() if v.is_Number}

    # ----- values and the ODE system -----------------------------------------------------------
    def split_assignments(self, assignments: dict[str, str]) -> tuple[dict, dict]:
        """``NAME=VALUE`` overrides -> (parameter values, input values).

        An input is a prescribed species or a reserved input (X, Y, Z, t, tr_sigma, J, theta),
        held at the given value; anything else is a ModelError naming what is known.
        """
        params, inputs = {}, {}
        for name, text in assignments.items():
            try:
                value = float(text)
            except ValueError:
                raise ModelError(f"--set {name}={text}: the value must be a number",
                                 file=self.file) from None
            if name in self.params:
                params[name] = value
            elif name in self.prescribed_species or name in RESERVED:
                inputs[name] = value
            else:
                inputs_known = self.prescribed_species + list(RESERVED)
                close = suggestion(name, list(self.params) + inputs_known)
                raise ModelError(f"--set {name}: not a parameter or input of the model",
                                 file=self.file,
                                 hint=(f"{close} " if close else "") +
                                      f"parameters: {', '.join(self.params) or 'none'}; inputs: "
                                      f"{', '.join(inputs_known)}")
        return params, inputs

    def parameter_values(self, overrides: dict[str, float] | None = None) -> dict[str, float]:
        """Numeric values of the tunable parameters, with overrides applied (unknown -> error)."""
        values = self.tunable_parameters()
        for key, value in (overrides or {}).items():
            if key not in self.params:
                close = suggestion(key, self.params)
                raise ModelError(f"--set {key}: no parameter named '{key}' in the model",
                                 file=self.file, hint=(f"{close} " if close else "")
                                 + "known parameters: " + (", ".join(self.params) or "none"))
            values[key] = float(value)
        return values

    def to_ode_system(self, overrides: dict[str, float] | None = None) -> OdeSystem:
        """The symbolic ODE system for the given parameter values (docs/theory.md §4).

        Overriding a derived parameter turns it into a tunable number. A mechanical input whose
        influence vanishes at these parameter values (e.g. a_amp = 0) is folded to its neutral
        value, so the system is then one-way coupled.
        """
        return ode_system(self, overrides)
