"""A netdsl Network out: SBML Level 3 Version 2 core (libsbml) and Antimony text.

One compartment ``cell`` of size 1 holds every species (concentrations). Each mass-action
reaction is an SBML reaction with kinetic law cell * (kf * prod(R^nu) - kr * prod(P^nu)); the
logic rules of one target become one production reaction with law cell * kH * OR(...), the
normalized Hill function written out (B c^n / (B - 1 + c^n) on max(c, 0)) and max(x, 0),
step, min and max as piecewise. Tunable parameters are constant parameters; derived parameters
and fields are assignment rules; prescribed species are boundary species set by an assignment
rule (or their value). The reserved inputs a model reads (X, Y, Z, tr_sigma, J, theta) become
constant parameters at their given (``--set``) or neutral value, with a warning; they carry a
``netdsl:input`` annotation so that importing the file again restores them as inputs. Time
``t`` is SBML's time.
"""

from __future__ import annotations

import re
import warnings

import libsbml
import sympy as sp

from netdsl.errors import NetdslError
from netdsl.formats.mathml import to_ast
from netdsl.formats.netfile import UnsupportedMath
from netdsl.network.model import Network
from netdsl.network.odesystem import COORDINATES, MECHANICAL, TIME
from netdsl.network.semantics import (NEUTRAL_MECHANICS, combine, flux, hill_option,
                                      production_constant, rule_term)

NETDSL_NS = "https://netdsl.org/sbml/input"
INPUT_ANNOTATION = ('<annotation><netdsl:input xmlns:netdsl="' + NETDSL_NS +
                    '" name="{name}"/></annotation>')
ANTIMONY_KEYWORDS = {
    "at", "after", "compartment", "const", "DNA", "delete", "end", "ext", "formula", "function",
    "gene", "has", "import", "in", "is", "model", "module", "operator", "reaction", "species",
    "substanceOnly", "unit", "var", "time", "priority", "fromTrigger", "persistent", "t0",
    "and", "or", "not", "xor", "true", "false", "pi", "exponentiale", "avogadro", "notanumber",
    "infinity", "inf", "nan", "e", "import", "deletes", "ln", "log", "log10", "exp", "abs",
    "sqrt", "sin", "cos", "tan", "piecewise", "sbo",
}


class _Model:
    """The exported content, independent of the writer (SBML or Antimony)."""

    def __init__(self, network: Network, assignments: dict[str, str]):
        params, inputs = network.split_assignments(assignments)
        self.network = network
        self.values = network.parameter_values(params)
        self.inputs = inputs
        taken = set(network.species) | set(network.params) | set(network.fields)
        self.cell = _unique("cell", taken)
        self.species = [        # (name, init value or expr, prescribed expr or None)
            (name, None, sp.Float(inputs[name]) if name in inputs else s.prescribed)
            if s.prescribed is not None else (name, s.init, None)
            for name, s in network.species.items()]
        self.constants = dict(self.values)   # name -> float
        self.rules = {                       # name -> expr (assignment rules: derived, fields)
            name: expr for name, expr in list(network.params.items())
            + list(network.fields.items()) if name not in self.constants}
        self.reactions = []                  # (id, reactants, products, law, reversible, mods)
        ids = taken | {self.cell}
        self._mass_action_reactions(ids)
        self._rule_reactions(ids)
        self.input_params = self._input_params()
        self.time = TIME

    def _mass_action_reactions(self, ids: set[str]) -> None:
        cell = sp.Symbol(self.cell)
        for i, r in enumerate(self.network.reactions, 1):
            rid = _unique(f"R{i}", ids)
            ids.add(rid)
            self.reactions.append((rid, r.reactants, r.products,
                                   cell * flux(r, r.k_forward, r.k_reverse),
                                   r.k_reverse is not None, []))

    def _rule_reactions(self, ids: set[str]) -> None:
        """One production reaction per rule target: cell * kH * OR(its rules)."""
        network = self.network
        combined: dict[str, sp.Expr] = {}
        for rule in network.rules:
            n, ec50, w = (hill_option(network, rule, k) for k in ("n", "EC50", "w"))
            combine(combined, rule.target, rule_term(rule, n, ec50, w))
        for target, logic in combined.items():
            rid = _unique(f"{target}_production", ids)
            ids.add(rid)
            law = sp.Symbol(self.cell) * production_constant(network, target) * logic
            mods = sorted({x.name for x in law.free_symbols if x.name in network.species}
                          - {target})
            self.reactions.append((rid, {}, {target: 1}, law, True, mods))

    def _input_params(self) -> dict[str, float]:
        """The reserved inputs the model reads, at their --set or neutral value (warned)."""
        exprs = [e for _, e in self.rules.items()] + [r[3] for r in self.reactions]
        exprs += [p for _, _, p in self.species if p is not None]
        exprs += [i for _, i, _ in self.species if i is not None]
        used = set()
        for e in exprs:
            used |= {x.name for x in sp.sympify(e).free_symbols}
        params = {name: float(self.inputs.get(name, NEUTRAL_MECHANICS.get(name, 0.0)))
                  for name in COORDINATES + MECHANICAL if name in used}
        if params:
            network = self.network
            listed = ", ".join(f"{k} = {v:g}" for k, v in params.items())
            warnings.warn(f"{network.file or network.name}: the model reads netdsl inputs that "
                          f"SBML has no notion of; exported as constant parameters: {listed} "
                          f"(change them with --set NAME=VALUE)", stacklevel=4)
        return params


def _unique(name: str, taken) -> str:
    out, i = name, 2
    while out in taken:
        out, i = f"{name}_{i}", i + 1
    return out


def _sid(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", name) or "model"


def _check(status: int, what: str) -> None:
    if status != libsbml.LIBSBML_OPERATION_SUCCESS:
        raise NetdslError(f"SBML export: cannot set {what} "
                          f"({libsbml.OperationReturnValue_toString(status)})")


def _math(expr, what: str) -> libsbml.ASTNode:
    try:
        return to_ast(expr)
    except UnsupportedMath as err:
        raise NetdslError(f"SBML export: {what}: {err}") from None


def _parameter(model: libsbml.Model, name: str, value: float | None) -> libsbml.Parameter:
    """A parameter: constant at ``value``, or (None) set by an assignment rule."""
    p = model.createParameter()
    p.setId(name)
    if value is not None:
        p.setValue(float(value))
    p.setConstant(value is not None)
    return p


def _assignment(model: libsbml.Model, name: str, expr, what: str, part: str) -> None:
    """An assignment rule name := expr (``what`` and ``part`` name it in errors)."""
    rule = model.createAssignmentRule()
    rule.setVariable(name)
    _check(rule.setMath(_math(expr, what)), f"{part} of {name}")


def _write_parameters(model: libsbml.Model, m: _Model) -> None:
    """Tunable parameters, the reserved inputs read (annotated) and derived parameters."""
    for name, value in m.constants.items():
        _parameter(model, name, value)
    for name, value in m.input_params.items():
        p = _parameter(model, name, value)
        p.setName(f"netdsl input {name}")
        _check(p.setAnnotation(INPUT_ANNOTATION.format(name=name)), f"annotation of {name}")
    for name, expr in m.rules.items():
        _parameter(model, name, None)
        _assignment(model, name, expr, f"parameter {name}", "math")


def _write_species(model: libsbml.Model, m: _Model) -> None:
    """Species in the one compartment: prescribed ones are boundary species."""
    for name, init, prescribed in m.species:
        s = model.createSpecies()
        s.setId(name)
        s.setCompartment(m.cell)
        s.setHasOnlySubstanceUnits(False)
        s.setBoundaryCondition(prescribed is not None)
        s.setConstant(False)
        value = sp.sympify(prescribed if prescribed is not None else init)
        if value.is_Number:
            s.setInitialConcentration(float(value))
        elif prescribed is not None:
            _assignment(model, name, value, f"prescribed value of {name}", "rule")
        else:
            s.setInitialConcentration(0.0)
            ia = model.createInitialAssignment()
            ia.setSymbol(name)
            _check(ia.setMath(_math(value, f"initial value of {name}")), f"init of {name}")


def _write_reactions(model: libsbml.Model, m: _Model) -> None:
    for rid, reactants, products, law, reversible, mods in m.reactions:
        r = model.createReaction()
        r.setId(rid)
        r.setReversible(reversible)
        for create, side in ((r.createReactant, reactants), (r.createProduct, products)):
            for sid, nu in side.items():
                ref = create()
                ref.setSpecies(sid)
                ref.setStoichiometry(float(nu))
                ref.setConstant(True)
        for sid in mods:
            if sid not in reactants and sid not in products:
                r.createModifier().setSpecies(sid)
        kl = r.createKineticLaw()
        _check(kl.setMath(_math(law, f"rate of {rid}")), f"kinetic law of {rid}")


def to_sbml(network: Network, assignments: dict[str, str] | None = None) -> str:
    """SBML L3V2 text of `network`; raises NetdslError if libsbml reports a consistency error."""
    m = _Model(network, assignments or {})
    doc = libsbml.SBMLDocument(3, 2)
    model = doc.createModel()
    model.setId(_sid(network.name))
    if network.file:
        model.setName(f"{network.name} (exported by netdsl from {network.file})")
    c = model.createCompartment()
    c.setId(m.cell)
    c.setSize(1.0)
    c.setConstant(True)
    c.setSpatialDimensions(3)
    _write_parameters(model, m)
    _write_species(model, m)
    _write_reactions(model, m)
    doc.checkConsistency()            # every category; units give warnings only (none declared)
    errors = [doc.getError(i) for i in range(doc.getNumErrors())
              if doc.getError(i).getSeverity() >= libsbml.LIBSBML_SEV_ERROR]
    if errors:
        raise NetdslError("SBML export failed libsbml's consistency check: " +
                          "; ".join(e.getMessage().strip() for e in errors[:3]))
    return libsbml.writeSBMLToString(doc)


def to_antimony(network: Network, assignments: dict[str, str] | None = None) -> str:
    """Antimony text of `network` (the same content as :func:`to_sbml`)."""
    m = _Model(network, assignments or {})
    names = {}
    taken = set(network.species) | set(network.params) | set(network.fields) | {m.cell}
    for name in sorted(taken | set(m.input_params) | {r[0] for r in m.reactions}):
        names[name] = _unique(name + "_", taken) if name in ANTIMONY_KEYWORDS else name
        taken.add(names[name])

    def math(expr, what):
        ast = _math(expr.xreplace({sp.Symbol(k): sp.Symbol(v) for k, v in names.items()
                                   if k != v}), what)
        return libsbml.formulaToL3String(ast)

    n = names.get
    out = [f"// {network.name}: exported by netdsl" +
           (f" from {network.file}" if network.file else ""),
           f"model {_sid(network.name)}()", "",
           f"  compartment {n(m.cell)} = 1;"]
    for name, init, prescribed in m.species:
        mark = "$" if prescribed is not None else ""
        out.append(f"  species {mark}{n(name)} in {n(m.cell)};")
    out.append("")
    for name, value in m.constants.items():
        out.append(f"  {n(name)} = {float(value)!r};")
    for name, value in m.input_params.items():
        out.append(f"  {n(name)} = {value!r};   // netdsl input {name}, held constant")
    for name, expr in m.rules.items():
        out.append(f"  {n(name)} := {math(expr, f'parameter {name}')};")
    for name, init, prescribed in m.species:
        if prescribed is not None:
            value = sp.sympify(prescribed)
            op = "=" if value.is_Number else ":="
            out.append(f"  {n(name)} {op} {math(value, f'prescribed value of {name}')};")
        else:
            out.append(f"  {n(name)} = {math(sp.sympify(init), f'initial value of {name}')};")
    out.append("")
    for rid, reactants, products, law, reversible, mods in m.reactions:
        side = lambda d: " + ".join((f"{nu} " if nu != 1 else "") + n(s) for s, nu in d.items())
        arrow = "=>" if not reversible else "->"
        out.append(f"  {n(rid)}: {side(reactants)} {arrow} {side(products)}; "
                   f"{math(law, f'rate of {rid}')};")
    out += ["", "end", ""]
    return "\n".join(out)
