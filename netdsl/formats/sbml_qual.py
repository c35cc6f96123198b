"""SBML-qual logic models (CellCollective, GINsim) -> netdsl logic rules (`.net` text).

Each Boolean qualitative species (maxLevel <= 1) becomes a species; each transition's function
terms become one rule for each output: the species is at level 1 when a term with result level 1
holds, or (default result level 1) when no term holds. Conditions are read from the MathML:
``A == 1``, ``A >= 1``, ``A > 0`` are ``A``; ``A == 0``, ``A < 1`` are ``!A``; ``and``, ``or``,
``not``, ``xor`` as themselves; thresholds may name a transition input. The continuous form is
the normalized-Hill one (the Odefy / Netflux approach): dX/dt = (L(rule) - X)/tau with the
file-level defaults n = 3, EC50 = 0.5 and tau = 1 (edit the `defaults` line and `param tau`).
Since the normalized Hill function maps 0 to 0 and 1 to 1 exactly, every Boolean fixed point
is a steady state of the continuous model. Species that are constant or have no transition
are prescribed inputs at their initial level.
"""

from __future__ import annotations

import libsbml
import sympy as sp

from netdsl.errors import ModelError
from netdsl.formats.names import NameMap
from netdsl.formats.netfile import NetFile
from netdsl.formats.sbml import read_document

HILL_N, HILL_EC50, TAU = 3, 0.5, 1
A = libsbml
TRUE, FALSE = ("true",), ("false",)


def _and(a, b):
    if a == FALSE or b == FALSE:
        return FALSE
    if a == TRUE:
        return b
    if b == TRUE:
        return a
    return ("and", a, b)


def _or(a, b):
    if a == TRUE or b == TRUE:
        return TRUE
    if a == FALSE:
        return b
    if b == FALSE:
        return a
    return ("or", a, b)


def _not(a):
    if a == TRUE:
        return FALSE
    if a == FALSE:
        return TRUE
    if a[0] == "not":
        return a[1]
    return ("not", a)


def logic_text(e, parent: str = "or") -> str:
    kind = e[0]
    if kind == "var":
        return e[1]
    if kind == "not":
        inner = logic_text(e[1], "not")
        return "!" + inner
    op = " & " if kind == "and" else " | "
    text = logic_text(e[1], kind) + op + logic_text(e[2], kind)
    needs = parent == "not" or (parent == "and" and kind == "or")
    return f"({text})" if needs else text


class _Qual:
    def __init__(self, doc, file: str):
        self.file = file
        self.model = doc.getModel()
        self.qual = self.model.getPlugin("qual")

    def error(self, message: str, hint: str | None = None) -> ModelError:
        return ModelError(message, file=self.file, hint=hint)

    def run(self) -> str:
        names = NameMap()
        self._read_species(names)
        rules = [rule for tr in self.qual.getListOfTransitions()
                 for rule in self._transition(tr)]     # (target id, logic, transition id)
        net = self._netfile(names)
        tau = names.fresh("tau")
        net.param(tau, TAU, "time constant of every species")
        net.defaults = {"n": HILL_N, "EC50": HILL_EC50}
        self._write_species(net, sp.Symbol(tau), {t for t, _, _ in rules})
        for target, logic, tid in rules:
            if self.species[target]["constant"] or logic == FALSE:
                continue
            name = self.species[target]["name"]
            if logic == TRUE:
                net.rule(f"=> {name} [w = 1]", f"transition {tid} (always on)")
            else:
                net.rule(f"{logic_text(self.rename(logic))} => {name}", f"transition {tid}")
        return net.text()

    def _read_species(self, names: NameMap) -> None:
        """self.species: id -> name, constant, initial level, label (Boolean species only)."""
        self.species = {}
        for s in self.qual.getListOfQualitativeSpecies():
            sid = s.getId()
            if s.isSetMaxLevel() and s.getMaxLevel() > 1:
                raise self.error(f"qualitative species '{sid}' is multi-valued (maxLevel "
                                 f"{s.getMaxLevel()}); only Boolean models are supported")
            level = s.getInitialLevel() if s.isSetInitialLevel() else 0
            self.species[sid] = {"name": names.add(sid), "constant": s.getConstant(),
                                 "level": level, "label": s.getName()}

    def _thresholds(self, tr, tid: str) -> dict:
        """Input id -> its threshold level (default 1) of one transition."""
        thresholds = {}
        for inp in tr.getListOfInputs():
            if inp.getQualitativeSpecies() not in self.species:
                raise self.error(f"transition '{tid}': input names unknown species "
                                 f"'{inp.getQualitativeSpecies()}'")
            if inp.isSetId():
                thresholds[inp.getId()] = inp.getThresholdLevel() \
                    if inp.isSetThresholdLevel() else 1
        return thresholds

    def _transition_logic(self, tr, tid: str):
        """When the transition's outputs are 1: the OR of its level-1 terms, or of none of its
        terms when the default level is 1."""
        thresholds = self._thresholds(tr, tid)
        terms = []
        for i in range(tr.getNumFunctionTerms()):
            ft = tr.getFunctionTerm(i)
            where = f"transition '{tid}', function term {i + 1}"
            terms.append((ft.getResultLevel(), self.logic(ft.getMath(), thresholds, where)))
        default = tr.getDefaultTerm().getResultLevel() if tr.isSetDefaultTerm() else 0
        for level, _ in terms:
            if level not in (0, 1):
                raise self.error(f"transition '{tid}': result level {level} (only Boolean "
                                 "models are supported)")
        ones = FALSE
        for level, logic in terms:
            if level == 1:
                ones = _or(ones, logic)
        if default == 1:
            none = TRUE
            for _, logic in terms:
                none = _and(none, _not(logic))
            ones = _or(ones, none)
        return ones

    def _transition(self, tr) -> list[tuple[str, tuple, str]]:
        """(target id, logic, transition id) for each output of one transition."""
        tid = tr.getId() or "<transition>"
        ones = self._transition_logic(tr, tid)
        rules = []
        for out in tr.getListOfOutputs():
            target = out.getQualitativeSpecies()
            if target not in self.species:
                raise self.error(f"transition '{tid}': output names unknown species "
                                 f"'{target}'")
            if out.isSetTransitionEffect() and out.getTransitionEffect() != \
                    libsbml.OUTPUT_TRANSITION_EFFECT_ASSIGNMENT_LEVEL:
                raise self.error(f"transition '{tid}': only the assignmentLevel "
                                 "transition effect is supported")
            rules.append((target, ones, tid))
        return rules

    def _netfile(self, names: NameMap) -> NetFile:
        title = self.model.getName() or self.model.getId() or "(unnamed)"
        return NetFile(names, source=self.file, fmt="SBML-qual", description=[
            f"logic model '{title}': {len(self.species)} species, "
            f"{self.qual.getNumTransitions()} transitions",
            "continuous form (normalized Hill, Odefy/Netflux): dX/dt = (L(rule) - X)/tau, "
            f"defaults n = {HILL_N}, EC50 = {HILL_EC50}, tau = {TAU};",
            "Boolean fixed points are steady states (f(0) = 0, f(1) = 1). Inputs (constant or "
            "without a transition) are prescribed at their initial level."])

    def _write_species(self, net: NetFile, tau: sp.Symbol, targets: set[str]) -> None:
        """Inputs (constant or without a transition) prescribed at their initial level; the
        others produced at 1/tau by their rules and decaying at 1/tau."""
        for sid, s in self.species.items():
            label = s["label"] if s["label"] and s["label"] != sid else None
            if s["constant"] or sid not in targets:
                why = "constant" if s["constant"] else "no transition"
                net.add_species(s["name"], prescribed=s["level"],
                                comment=f"input ({why})" + (f"; {label}" if label else ""))
            else:
                net.add_species(s["name"], init=s["level"], kH=1 / tau, comment=label)
                net.reaction({s["name"]: 1}, {}, 1 / tau)

    def rename(self, e):
        """The logic expression e with species ids replaced by their netdsl names."""
        if e[0] == "var":
            return ("var", self.species[e[1]]["name"])
        return (e[0], *(self.rename(x) for x in e[1:]))

    def logic(self, node, thresholds: dict, where: str):
        t = node.getType()
        kids = [node.getChild(i) for i in range(node.getNumChildren())]
        if t == A.AST_CONSTANT_TRUE:
            return TRUE
        if t == A.AST_CONSTANT_FALSE:
            return FALSE
        if t == A.AST_LOGICAL_AND:
            out = TRUE
            for k in kids:
                out = _and(out, self.logic(k, thresholds, where))
            return out
        if t == A.AST_LOGICAL_OR:
            out = FALSE
            for k in kids:
                out = _or(out, self.logic(k, thresholds, where))
            return out
        if t == A.AST_LOGICAL_NOT:
            return _not(self.logic(kids[0], thresholds, where))
        if t == A.AST_LOGICAL_XOR:
            out = FALSE
            for k in kids:
                x = self.logic(k, thresholds, where)
                out = _or(_and(out, _not(x)), _and(_not(out), x))
            return out
        if t == A.AST_NAME and node.getName() in self.species:
            return ("var", node.getName())
        if t in (A.AST_RELATIONAL_EQ, A.AST_RELATIONAL_NEQ, A.AST_RELATIONAL_GEQ,
                 A.AST_RELATIONAL_GT, A.AST_RELATIONAL_LT, A.AST_RELATIONAL_LEQ) \
                and len(kids) == 2:
            return self.comparison(t, kids, thresholds, where)
        raise self.error(f"{where}: cannot read '{libsbml.formulaToL3String(node)}' as a "
                         "Boolean condition on species levels")

    def comparison(self, t, kids, thresholds, where):
        def level(node):
            if node.getType() == A.AST_INTEGER:
                return node.getInteger()
            if node.getType() in (A.AST_REAL, A.AST_REAL_E):
                return node.getReal()
            if node.getType() == A.AST_NAME and node.getName() in thresholds:
                return thresholds[node.getName()]
            return None
        a, b = kids
        flip = {A.AST_RELATIONAL_GEQ: A.AST_RELATIONAL_LEQ, A.AST_RELATIONAL_LEQ:
                A.AST_RELATIONAL_GEQ, A.AST_RELATIONAL_GT: A.AST_RELATIONAL_LT,
                A.AST_RELATIONAL_LT: A.AST_RELATIONAL_GT}
        if a.getType() == A.AST_NAME and a.getName() in self.species:
            name, value = a.getName(), level(b)
        elif b.getType() == A.AST_NAME and b.getName() in self.species:
            name, value, t = b.getName(), level(a), flip.get(t, t)
        else:
            name, value = None, None
        if name is None or value is None:
            raise self.error(f"{where}: a comparison must relate a species to a level "
                             f"(got '{libsbml.formulaToL3String(kids[0])}' and "
                             f"'{libsbml.formulaToL3String(kids[1])}')")
        on = {A.AST_RELATIONAL_EQ: lambda x: x == value, A.AST_RELATIONAL_NEQ: lambda x: x != value,
              A.AST_RELATIONAL_GEQ: lambda x: x >= value, A.AST_RELATIONAL_GT: lambda x: x > value,
              A.AST_RELATIONAL_LT: lambda x: x < value, A.AST_RELATIONAL_LEQ: lambda x: x <= value}[t]
        at0, at1 = on(0), on(1)
        if at0 and at1:
            return TRUE
        if not at0 and not at1:
            return FALSE
        return ("var", name) if at1 else ("not", ("var", name))


def qual_to_net(path: str) -> str:
    doc = read_document(path)
    plugin = doc.getModel().getPlugin("qual")
    if plugin is None or plugin.getNumQualitativeSpecies() == 0:
        raise ModelError("no qualitative species: this is not an SBML-qual model", file=str(path),
                         hint="import it as --format sbml")
    return _Qual(doc, str(path)).run()
