"""What a Network means: its symbolic ODE system (docs/theory.md §4), checked on the way.

``ode_system(network, overrides)`` is ``Network.to_ode_system``. The pieces of the semantics
that the SBML export writes out as well live here once: the mass-action flux of a reaction,
a rule's Hill options and logic term, the OR that combines the rules of one target and the
production constant kH of that target.

``network`` arguments are ``netdsl.network.model.Network`` (which imports this module), ``r``
its Reactions and ``rule`` its Rules; a logic expression is nested tuples ("var", name) |
("not", e) | ("and", a, b) | ("or", a, b).
"""

from __future__ import annotations

import difflib
import math
import warnings

import sympy as sp

from netdsl.errors import Location, ModelError, ModelWarning
from netdsl.network.functions import Hill, Pos, check_hill_parameters
from netdsl.network.odesystem import COORDINATES, MECHANICAL, RESERVED, TIME, OdeSystem

NEUTRAL_MECHANICS = {"tr_sigma": 0.0, "J": 1.0, "theta": 1.0}
DEFAULT_HILL = {"n": 1.4, "EC50": 0.5, "w": 1.0, "kH": 1.0}


# ----- the semantics shared with the export ---------------------------------------------------
def mass_action(side: dict[str, int], combinatoric: bool) -> sp.Expr:
    """prod c**nu over one side of a reaction (divided by prod nu! when combinatoric)."""
    term = sp.Integer(1)
    for name, nu in side.items():
        term *= sp.Symbol(name) ** int(nu)
        if combinatoric:
            term /= sp.factorial(int(nu))
    return term


def flux(r, kf: sp.Expr, kr: sp.Expr | None) -> sp.Expr:
    """Net mass-action flux of reaction r at forward rate kf (and reverse rate kr)."""
    out = kf * mass_action(r.reactants, r.combinatoric)
    if kr is not None:
        out -= kr * mass_action(r.products, r.combinatoric)
    return out


def hill_option(network, rule, key: str) -> sp.Expr:
    """The rule's n, EC50 or w: its own, else the network's default, else DEFAULT_HILL."""
    value = getattr(rule, key)
    if value is None:
        value = network.defaults.get(key, sp.Float(DEFAULT_HILL[key]))
    return value


def production_constant(network, target: str) -> sp.Expr:
    """kH of a rule target: the species' own, else the network's default, else 1."""
    kH = network.species[target].kH
    return kH if kH is not None else network.defaults.get("kH", sp.Float(1.0))


def logic(expr, n: sp.Expr, ec50: sp.Expr) -> sp.Expr:
    """L(expr): Hill of a name, max(1 - L, 0) of a negation, L(a) L(b) of an and,
    L(a) + L(b) - L(a) L(b) of an or."""
    kind = expr[0]
    if kind == "var":
        return Hill(sp.Symbol(expr[1]), n, ec50)
    if kind == "not":
        return Pos(1 - logic(expr[1], n, ec50))
    a, b = logic(expr[1], n, ec50), logic(expr[2], n, ec50)
    return a * b if kind == "and" else a + b - a * b


def rule_term(rule, n: sp.Expr, ec50: sp.Expr, w: sp.Expr) -> sp.Expr:
    """w L(expr), or the constant w of a rule without a left side."""
    return w if rule.expr is None else w * logic(rule.expr, n, ec50)


def combine(combined: dict[str, sp.Expr], target: str, term: sp.Expr) -> None:
    """OR one more rule term into ``combined[target]`` (a + b - a b), in place."""
    previous = combined.get(target)
    combined[target] = term if previous is None else previous + term - previous * term


# ----- checks of one conversion ---------------------------------------------------------------
def suggestion(name: str, candidates) -> str | None:
    """"did you mean 'X'?" for the candidate nearest to ``name`` (difflib), or None."""
    close = difflib.get_close_matches(name, sorted(candidates), n=1)
    return f"did you mean '{close[0]}'?" if close else None


class Scope:
    """The lookup tables of one conversion, built once (not per expression): tunable values,
    their sympy Floats (symbol -> Float), derived parameters and fields (symbol ->
    definition), every name allowed in a resolved expression and the names of the overridden
    parameters with the model's own definition of each."""

    def __init__(self, network, values: dict[str, float], overridden=()):
        self.values = values
        self.numeric = {sp.Symbol(k): sp.Float(v) for k, v in values.items()}
        self.derived = {sp.Symbol(k): v for k, v in network.params.items() if k not in values}
        self.derived.update({sp.Symbol(k): v for k, v in network.fields.items()})
        self.allowed = set(values) | set(network.species) | set(RESERVED)
        self.species = set(network.species)
        self.depth = len(network.params) + len(network.fields) + 2
        self.overridden = {k: network.params[k] for k in overridden}

    def error(self, loc: Location, message: str, *exprs: sp.Expr, hint: str | None = None
              ) -> ModelError:
        """loc.error(message); when the (resolved) exprs read overridden parameters, the
        message says that their values came from an override, not from this line."""
        names = sorted({s.name for e in exprs for s in sp.sympify(e).free_symbols}
                       & set(self.overridden))
        if not names:
            return loc.error(message, hint=hint)
        noted = message + "; " + ", ".join(f"{n} = {self.values[n]:g}" for n in names) + \
            " comes from --set / the scene's [parameters] (params= in Python)"
        own = "the model's own definition: " + ", ".join(
            f"{n} = {_shown(self.overridden[n])}" for n in names)
        err = loc.error(noted, hint=own + (f"; {hint}" if hint else ""))
        err.overrides, err.without_override = tuple(names), (message, hint)
        return err

    def resolve(self, expr: sp.Expr, loc: Location, what: str) -> sp.Expr:
        """Substitute derived parameters and fields (recursively; ``check_definitions`` has
        excluded cycles); check every name is known."""
        for _ in range(self.depth):
            derived = {s: self.derived[s] for s in expr.free_symbols if s in self.derived}
            if not derived:
                break
            expr = expr.xreplace(derived)
        unknown = sorted(s.name for s in expr.free_symbols if s.name not in self.allowed)
        if unknown:
            raise loc.error(f"undeclared name '{unknown[0]}' in {what}",
                            hint=_declare_hint(unknown[0], self.allowed))
        return expr

    def constant(self, expr: sp.Expr, loc: Location, what: str) -> float:
        """Evaluate an expression that must depend on parameters only."""
        resolved = self.resolve(expr, loc, what)
        expr = resolved.xreplace(self.numeric)
        if expr.free_symbols:
            names = ", ".join(sorted(s.name for s in expr.free_symbols))
            raise loc.error(f"{what} must be a constant, but depends on {names}")
        try:
            value = float(expr)
        except TypeError:              # zoo, nan or a complex number
            value = math.nan
        if not math.isfinite(value):
            raise self.error(loc, f"{what} is not a finite real number ({expr})", resolved)
        return value

    def nonnegative(self, expr: sp.Expr, loc: Location, what: str) -> float:
        value = self.constant(expr, loc, what)
        if value < 0:
            raise self.error(loc, f"{what} must be >= 0 (got {value:g})",
                             self.resolve(expr, loc, what))
        return value

    def rate(self, k: sp.Expr, loc: Location) -> sp.Expr:
        """A rate constant, resolved: finite, real, >= 0 and free of species."""
        k = self.resolve(k, loc, "rate")
        numeric = k.xreplace(self.numeric)
        if not numeric.free_symbols and (numeric.is_finite is False or numeric.is_real is False
                                         or numeric.has(sp.zoo, sp.nan, sp.I)):
            raise self.error(loc, f"rate constant {k} is not a finite real number ({numeric})",
                             k)
        if numeric.is_Number and float(numeric) < 0:
            raise self.error(loc, f"negative rate constant ({k} = {float(numeric):g})", k,
                             hint="rate constants must be >= 0; write the reverse reaction "
                                  "instead")
        species_in_rate = sorted(s.name for s in k.free_symbols if s.name in self.species)
        if species_in_rate:
            raise loc.error(f"rate expression reads species '{species_in_rate[0]}'",
                            hint="mass action multiplies by the reactants itself; "
                                 "use a logic rule (=>) for regulation")
        return k


def _shown(expr: sp.Expr) -> str:
    """A definition as the user wrote it: a number by %g, else the expression."""
    return f"{float(expr):g}" if expr.is_Number else str(expr)


def _declare_hint(name: str, candidates) -> str:
    """Did-you-mean (difflib) and how to declare ``name``, for an undeclared name."""
    declare = f"declare it with 'param {name} = ...' or as a species"
    close = suggestion(name, candidates)
    return f"{close} (or {declare})" if close else declare


def _cycle(reads: dict[str, list[str]]) -> list[str] | None:
    """A loop a -> b -> ... -> a of the graph name -> names it reads (declaration order
    first), or None."""
    state: dict[str, int] = {}          # 1: on the current path, 2: finished
    path: list[str] = []

    def visit(name: str) -> list[str] | None:
        state[name] = 1
        path.append(name)
        for other in reads[name]:
            if state.get(other) == 1:
                return path[path.index(other):] + [other]
            if other not in state:
                found = visit(other)
                if found:
                    return found
        state[name] = 2
        path.pop()
        return None

    for name in reads:
        found = None if name in state else visit(name)
        if found:
            return found
    return None


def check_definitions(network, values: dict[str, float]) -> None:
    """Each derived parameter and field reads only declared names and none is defined through
    itself; errors are located at the definition (a loop is named: a -> b -> a)."""
    derived = {k: v for k, v in network.params.items() if k not in values}
    derived.update(network.fields)
    order = {n: i for i, n in enumerate(network.locations)}      # declaration order
    derived = dict(sorted(derived.items(), key=lambda item: order.get(item[0], len(order))))
    known = set(network.params) | set(network.fields) | set(network.species) | set(RESERVED)
    reads = {}
    for name, expr in derived.items():
        loc = network.locations.get(name, Location(file=network.file))
        names = sorted(s.name for s in expr.free_symbols)
        unknown = [n for n in names if n not in known]
        if unknown:
            raise loc.error(f"undeclared name '{unknown[0]}' in the definition of '{name}'",
                            hint=_declare_hint(unknown[0], known - {name}))
        reads[name] = [n for n in names if n in derived]
    loop = _cycle(reads)
    if loop:
        loc = network.locations.get(loop[0], Location(file=network.file))
        raise loc.error(f"circular definition: {' -> '.join(loop)}",
                        hint="a parameter or field cannot be defined through itself; "
                             "give one of them a number")


def _known(network, name: str, loc: Location, what: str) -> None:
    if name not in network.species:
        if name in network.params or name in network.fields:
            hint = f"'{name}' is a parameter/field, not a species"
        else:
            close = suggestion(name, network.species)
            hint = f"{close} (or declare it: species {name})" if close \
                else f"declare it: species {name}"
        raise loc.error(f"unknown species '{name}' in {what}", hint=hint)


def _logic_names(expr) -> list[str]:
    if expr is None:
        return []
    if expr[0] == "var":
        return [expr[1]]
    return [n for sub in expr[1:] for n in _logic_names(sub)]


# ----- the right-hand sides -------------------------------------------------------------------
class _Terms:
    """The summands of each solved species' rate (summed once at the end) and the species some
    reaction or rule touches."""

    def __init__(self, solved: list[str]):
        self.terms: dict[str, list[sp.Expr]] = {name: [] for name in solved}
        self.touched: set[str] = set()

    def rhs(self) -> dict[str, sp.Expr]:
        return {name: sp.Add(*parts) for name, parts in self.terms.items()}


def _check_reaction(network, r) -> None:
    for name in list(r.reactants) + list(r.products):
        _known(network, name, r.loc, "reaction")
        if name in r.products and network.species[name].prescribed is not None:
            raise r.loc.error(f"prescribed species '{name}' cannot be a product")
    for name, nu in list(r.reactants.items()) + list(r.products.items()):
        if not (float(nu).is_integer() and nu > 0):
            raise r.loc.error(f"stoichiometric coefficient of '{name}' must be a "
                              f"positive integer (got {nu})")


def _add_reactions(network, scope: Scope, terms: _Terms) -> None:
    """Each reaction's flux, times -nu for its (solved) reactants and nu for its products."""
    for r in network.reactions:
        _check_reaction(network, r)
        kf = scope.rate(r.k_forward, r.loc)
        kr = None if r.k_reverse is None else scope.rate(r.k_reverse, r.loc)
        f = flux(r, kf, kr)
        for name, nu in r.reactants.items():
            if name in terms.terms:
                terms.terms[name].append(-int(nu) * f)
            terms.touched.add(name)
        for name, nu in r.products.items():
            terms.terms[name].append(int(nu) * f)
            terms.touched.add(name)


def _checked_rule_term(network, scope: Scope, rule) -> sp.Expr:
    """w L(expr) of one rule, with n, EC50, w resolved and checked (0 <= w <= 1, valid Hill)."""
    n = scope.resolve(hill_option(network, rule, "n"), rule.loc, "Hill n")
    ec50 = scope.resolve(hill_option(network, rule, "EC50"), rule.loc, "EC50")
    w = scope.resolve(hill_option(network, rule, "w"), rule.loc, "weight w")
    w_value = w.xreplace(scope.numeric)
    if w_value.is_number and not (w_value.is_real and 0 <= float(w_value) <= 1):
        shown = f"{float(w_value):g}" if w_value.is_real else "not a real number"
        raise scope.error(rule.loc, f"logic weight w = {shown} is outside [0, 1]", w,
                          hint="a rule contributes w*L(expr), combined by OR; "
                               "the normalized-Hill semantics defines 0 <= w <= 1")
    if rule.expr is not None:
        reason = check_hill_parameters(scope.constant(n, rule.loc, "Hill n"),
                                       scope.constant(ec50, rule.loc, "EC50"))
        if reason:
            raise scope.error(rule.loc, reason, n, ec50)
    return rule_term(rule, n, ec50, w)


def _add_rules(network, scope: Scope, terms: _Terms) -> None:
    """kH times the OR of the rules of each target."""
    combined: dict[str, sp.Expr] = {}
    for rule in network.rules:
        _known(network, rule.target, rule.loc, "rule target")
        if network.species[rule.target].prescribed is not None:
            raise rule.loc.error(f"prescribed species '{rule.target}' cannot be a rule target")
        for name in _logic_names(rule.expr):
            _known(network, name, rule.loc, "rule")
            terms.touched.add(name)
        terms.touched.add(rule.target)
        combine(combined, rule.target, _checked_rule_term(network, scope, rule))
    for target, value in combined.items():
        kH = scope.rate(production_constant(network, target), network.species[target].loc)
        terms.terms[target].append(kH * value)


def _warn_untouched(network, touched: set[str]) -> None:
    for name, s in network.species.items():
        if name not in touched:
            # stacklevel: the caller of Network.to_ode_system
            warnings.warn(f"{_where(s.loc, network.file)}: species '{name}' is never produced "
                          f"or consumed", ModelWarning, stacklevel=4)


def _prescribed(network, scope: Scope, solved: list[str]) -> dict:
    """symbol -> resolved prescribed value of each prescribed species (none reads a solved
    species)."""
    prescribed = {sp.Symbol(n): scope.resolve(s.prescribed, s.loc, f"prescribed value of '{n}'")
                  for n, s in network.species.items() if s.prescribed is not None}
    bad = [n for n, e in prescribed.items()
           if any(sym.name in solved for sym in e.free_symbols)]
    if bad:
        raise network.species[bad[0].name].loc.error(
            f"prescribed value of '{bad[0].name}' reads a solved species")
    return prescribed


def ode_system(network, overrides: dict[str, float] | None = None) -> OdeSystem:
    """The symbolic ODE system of ``network`` for the given parameter values (see
    ``Network.to_ode_system``)."""
    if not network.species:
        raise ModelError("no species declared", file=network.file,
                         hint="a network needs at least one species, e.g. 'species A'")
    values = network.parameter_values(overrides)
    check_definitions(network, values)
    scope = Scope(network, values, overrides or {})
    solved = network.solved_species
    terms = _Terms(solved)
    _add_reactions(network, scope, terms)
    _add_rules(network, scope, terms)
    rhs = terms.rhs()
    _warn_untouched(network, terms.touched)
    prescribed = _prescribed(network, scope, solved)
    exprs = _fold_mechanics([rhs[n] for n in solved] + list(prescribed.values()), values)
    used = set().union(*(e.free_symbols for e in exprs)) if exprs else set()
    inputs = [sp.Symbol(n) for n in network.prescribed_species]
    inputs += [sp.Symbol(n) for n in COORDINATES + (TIME,) + MECHANICAL
               if sp.Symbol(n) in used]
    species = [(n, network.species[n]) for n in solved]
    return OdeSystem(
        states=tuple(sp.Symbol(n) for n in solved),
        inputs=tuple(inputs),
        params=tuple(sp.Symbol(n) for n in values),
        param_values=tuple(values.values()),
        rhs=tuple(exprs[:len(solved)]),
        prescribed=dict(zip(prescribed, exprs[len(solved):])),
        diffusivity=tuple(scope.nonnegative(s.D, s.loc, f"diffusivity D of '{n}'")
                          for n, s in species),
        initial=tuple(scope.nonnegative(s.init, s.loc, f"initial value of '{n}'")
                      for n, s in species),
        name=network.name,
    )


def _fold_mechanics(exprs: list[sp.Expr], values: dict[str, float]) -> list[sp.Expr]:
    """Replace mechanical inputs that have no influence at these parameter values."""
    numeric = {sp.Symbol(k): sp.Float(v) for k, v in values.items()}
    for name, neutral in NEUTRAL_MECHANICS.items():
        m = sp.Symbol(name)
        if not any(m in e.free_symbols for e in exprs):
            continue
        # an expression without m has influence 0: differentiate only those that read m
        influence = [sp.simplify(sp.diff(e, m).xreplace(numeric)) for e in exprs
                     if m in e.free_symbols]
        if all(d.is_zero for d in influence):
            exprs = [e.xreplace({m: sp.Float(neutral)}) for e in exprs]
    return exprs


def _where(loc: Location, file: str | None) -> str:
    text = loc.file or file or "<model>"
    return f"{text}:{loc.line}" if loc.line else text
