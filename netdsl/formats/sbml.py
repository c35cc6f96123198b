"""SBML (core, Level 2 and 3) -> `.net` text, read with python-libsbml.

Semantics (README "Bring your model"):
- compartments are parameters (their size); species are concentrations unless
  ``hasOnlySubstanceUnits`` (then amounts). A kinetic law is an amount rate, so a concentration
  species changes by stoichiometry x law / compartment size (x its conversion factor).
- A reaction whose law, so scaled, is k * prod(reactant^stoichiometry) (k free of species; the
  reversible form kf * prod(R) - kr * prod(P) too) is written as a netdsl mass-action reaction;
  any other law becomes ``param <reaction id> = <law>`` and a rate term of each species it changes.
- boundary or constant species without rules are prescribed inputs (their initial value, so
  ``--set`` can change them); a species set by an assignment rule is prescribed by that rule,
  or a derived parameter when the rule reads solved species; either way an output column,
  after the solved species; rate rules are rates; parameters
  with a rate rule are solved species; assignment rules give derived parameters; initial
  assignments give initial values; function definitions are expanded; reaction-local parameters
  keep their id unless it clashes (then ``<reaction>_<id>``).
- events, delays, algebraic rules, fast reactions, variable compartments and variable
  stoichiometry are not supported: the import lists every such element by id and writes nothing.
"""

from __future__ import annotations

from collections import Counter

import libsbml
import sympy as sp

from netdsl.errors import ModelError
from netdsl.formats.mathml import MathConverter
from netdsl.formats.names import NameMap
from netdsl.formats.netfile import NetFile, UnsupportedMath
from netdsl.network.odesystem import RESERVED

NETDSL_NS = "https://netdsl.org/sbml/input"

def read_document(path: str) -> libsbml.SBMLDocument:
    """The SBML document at `path`; a ModelError for unreadable or invalid XML."""
    doc = libsbml.readSBMLFromFile(str(path))
    problems = [doc.getError(i) for i in range(doc.getNumErrors())
                if doc.getError(i).getSeverity() >= libsbml.LIBSBML_SEV_ERROR]
    if problems:
        err = problems[0]
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ModelError(f"not valid SBML: {err.getMessage().strip()}{more}", file=str(path),
                         line=err.getLine() or 1)
    if doc.getModel() is None:
        raise ModelError("the SBML document has no <model>", file=str(path),
                         line=doc.getLine() or 1, column=doc.getColumn() or None)
    return doc


def is_qual(doc: libsbml.SBMLDocument) -> bool:
    plugin = doc.getModel().getPlugin("qual")
    return plugin is not None and plugin.getNumQualitativeSpecies() > 0


def _label(element) -> str:
    return element.getId() or element.getMetaId() or f"<{element.getElementName()}>"


class _Import:
    def __init__(self, doc: libsbml.SBMLDocument, file: str):
        self.doc, self.file = doc, file
        self.model = doc.getModel()
        self.problems: list[str] = []
        self.names = NameMap()

    def unsupported(self, what: str, element) -> None:
        self.problems.append(f"{what} '{_label(element)}'")

    def run(self) -> str:
        m = self.model
        self._check_structure()
        # ----- names: every global SId gets a netdsl name ---------------------------------
        self.comps = {c.getId(): c for c in m.getListOfCompartments()}
        self.species = {s.getId(): s for s in m.getListOfSpecies()}
        self.params = {p.getId(): p for p in m.getListOfParameters()}
        self.reacts = {r.getId(): r for r in m.getListOfReactions()}
        sym: dict[str, sp.Expr] = {}
        # parameters netdsl exported for its own inputs (X, Y, Z, tr_sigma, J, theta) are inputs
        self.inputs = {pid for pid, p in self.params.items()
                       if pid in RESERVED and p.isSetAnnotation()
                       and NETDSL_NS in p.getAnnotationString()}
        for pid in self.inputs:
            sym[pid] = sp.Symbol(pid)
            del self.params[pid]
        for table, prefix in ((self.species, "s"), (self.comps, "c"), (self.params, "p"),
                              (self.reacts, "r")):
            for sid in table:
                sym[sid] = sp.Symbol(self.names.add(sid, prefix=prefix))
        self.sym = sym
        functions = {f.getId(): f.getMath() for f in m.getListOfFunctionDefinitions()
                     if f.getMath() is not None}
        self.math = MathConverter(sym, functions)
        # ----- rules and initial assignments ---------------------------------------------
        self.assign, self.rate = {}, {}
        for rule in m.getListOfRules():
            if rule.isAlgebraic():
                self.unsupported("algebraic rule", rule)
                continue
            var = rule.getVariable()
            expr = self._convert(rule.getMath(), f"rule for '{var}'")
            (self.assign if rule.isAssignment() else self.rate)[var] = expr
        self.initial = {ia.getSymbol(): self._convert(ia.getMath(),
                                                      f"initial assignment of '{ia.getSymbol()}'")
                        for ia in m.getListOfInitialAssignments()}
        for cid, c in self.comps.items():
            if cid in self.assign or cid in self.rate:
                self.unsupported("variable compartment (a rule changes its size)", c)

        net = NetFile(self.names, source=self.file, fmt="SBML",
                      description=self._description())
        self.net = net
        self._species_kinds()
        self._compartments()
        self._parameters()
        self._reactions()
        self._fail_if_problems()
        self._species()
        for var, expr in self.rate.items():
            if var in self.species or var in self.params:
                net.add_flux(self.names.by_original[var], expr, f"rate rule for {var}")
        return net.text()

    # ----- checks -------------------------------------------------------------------------
    def _check_structure(self) -> None:
        m = self.model
        for e in m.getListOfEvents():
            self.unsupported("event", e)
        for r in m.getListOfReactions():
            if r.isSetFast() and r.getFast():
                self.unsupported("fast reaction", r)
            for sr in list(r.getListOfReactants()) + list(r.getListOfProducts()):
                if m.getLevel() < 3 and sr.isSetStoichiometryMath():
                    self.unsupported(f"stoichiometryMath in reaction '{r.getId()}'", sr)
        ids = {sr.getId() for r in m.getListOfReactions()
               for sr in list(r.getListOfReactants()) + list(r.getListOfProducts())
               if sr.isSetId()}
        for rule in m.getListOfRules():
            if not rule.isAlgebraic() and rule.getVariable() in ids:
                self.problems.append(f"variable stoichiometry '{rule.getVariable()}'")
        for ia in m.getListOfInitialAssignments():
            if ia.getSymbol() in ids:
                self.problems.append(f"variable stoichiometry '{ia.getSymbol()}'")

    def _fail_if_problems(self) -> None:
        if self.problems:
            unique = list(dict.fromkeys(self.problems))
            raise ModelError("unsupported SBML: " + "; ".join(unique), file=self.file,
                             hint="netdsl imports reactions, rules and initial assignments; "
                                  "remove or replace these elements (nothing was written)")

    def _convert(self, ast, where: str, local=None) -> sp.Expr:
        try:
            return self.math.convert(ast, local)
        except UnsupportedMath as err:
            self.problems.append(f"{err} in {where}")
            return sp.Integer(0)

    def _description(self) -> list[str]:
        m = self.model
        title = m.getName() or m.getId() or "(unnamed model)"
        return [f"model '{title}' (SBML Level {m.getLevel()} Version {m.getVersion()}): "
                f"{m.getNumSpecies()} species, {m.getNumReactions()} reactions, "
                f"{m.getNumRules()} rules",
                "species are concentrations (amounts where hasOnlySubstanceUnits); a kinetic law "
                "is divided by its compartment's size"] + self._time_unit()

    def _time_unit(self) -> list[str]:
        """A line naming the model's time unit (netdsl's t and --t-end/--dt are in it)."""
        m = self.model
        unit = m.getTimeUnits() if m.getLevel() >= 3 and m.isSetTimeUnits() else ""
        if not unit:
            return []
        ud = m.getUnitDefinition(unit)
        meaning = f" = {libsbml.UnitDefinition.printUnits(ud, True).strip()}" if ud else ""
        return [f"time is in the model's unit '{unit}'{meaning}: read t, --t-end and --dt in it"]

    # ----- values ---------------------------------------------------------------------------
    def _value(self, sid: str, element, value, is_set: bool) -> sp.Expr:
        if sid in self.initial:
            return self._init_constant(self.initial[sid])
        if is_set:
            return sp.Float(value) if value != int(value) else sp.Integer(int(value))
        self.net.notes.append(f"'{sid}' has no value in the SBML; set to 0")
        return sp.Integer(0)

    def _compartments(self) -> None:
        for cid, c in self.comps.items():
            name = self.names.by_original[cid]
            if not (c.isSetSize() or cid in self.initial):
                self.net.notes.append(f"compartment '{cid}' has no size; using 1")
            value = self._value(cid, c, c.getSize() if c.isSetSize() else 1.0, True)
            self.net.param(name, value, f"compartment {cid}")

    def _parameters(self) -> None:
        for pid, p in self.params.items():
            name = self.names.by_original[pid]
            if pid in self.rate:
                continue                                    # a solved species (below)
            if pid in self.assign:
                self.net.param(name, self.assign[pid], f"assignment rule for {pid}")
            else:
                self.net.param(name, self._value(pid, p, p.getValue(), p.isSetValue()))

    def _species_kinds(self) -> None:
        """kind per species: state | prescribed | derived."""
        self.kind, self.scale = {}, {}
        m = self.model
        model_cf = m.getConversionFactor() if m.getLevel() >= 3 and \
            m.isSetConversionFactor() else None
        for sid, s in self.species.items():
            if sid in self.rate:
                self.kind[sid] = "state"
            elif sid in self.assign:
                self.kind[sid] = "assigned"
            elif s.getBoundaryCondition() or s.getConstant():
                self.kind[sid] = "prescribed"
            else:
                self.kind[sid] = "state"
            scale = sp.Integer(1)
            if not s.getHasOnlySubstanceUnits():
                scale = 1 / self.sym[s.getCompartment()]
            cf = s.getConversionFactor() if m.getLevel() >= 3 and s.isSetConversionFactor() \
                else model_cf
            if cf:
                scale = scale * self.sym[cf]
            self.scale[sid] = scale
        # an assignment rule that reads solved species (through any derived name) is a
        # derived parameter; otherwise the species is a prescribed input
        states = {self.sym[s] for s, k in self.kind.items() if k == "state"}
        states |= {self.sym[p] for p in self.params if p in self.rate}
        for sid, k in list(self.kind.items()):
            if k == "assigned":
                reads = self._expand(self.assign[sid]).free_symbols
                self.kind[sid] = "derived" if reads & (states | {self.sym[r]
                                                               for r in self.reacts}) \
                    else "prescribed"
        self.netdsl_species = {self.sym[s] for s, k in self.kind.items()
                               if k in ("state", "prescribed")}
        self.netdsl_species |= {self.sym[p] for p in self.params if p in self.rate}

    def _expand(self, expr: sp.Expr) -> sp.Expr:
        """`expr` with derived names (assignment rules, reaction rates) substituted."""
        kind = getattr(self, "kind", {})
        subs = {self.sym[v]: e for v, e in self.assign.items()
                if v in self.sym and kind.get(v) != "prescribed"}
        subs.update(getattr(self, "laws", {}))
        for _ in range(50):
            new = expr.xreplace(subs)
            if new == expr:
                return new
            expr = new
        return expr

    def _initial(self, sid: str, s) -> sp.Expr:
        if sid in self.initial:
            return self.initial[sid]
        if sid in self.assign:
            return self.assign[sid]
        comp = self.sym[s.getCompartment()]
        if s.isSetInitialConcentration():
            v = sp.Float(s.getInitialConcentration())
            return v * comp if s.getHasOnlySubstanceUnits() else v
        if s.isSetInitialAmount():
            v = sp.Float(s.getInitialAmount())
            return v if s.getHasOnlySubstanceUnits() else v / comp
        self.net.notes.append(f"species '{sid}' has no initial value; set to 0")
        return sp.Integer(0)

    def _init_constant(self, expr: sp.Expr) -> sp.Expr:
        """An initial value that reads species/derived names, as an expression of parameters."""
        if not hasattr(self, "_init_subs"):
            subs = {self.sym[s]: self._initial(s, sp_) for s, sp_ in self.species.items()
                    if self.kind.get(s) != "derived"}
            for p, pp in self.params.items():
                if p in self.rate:
                    subs[self.sym[p]] = self.initial.get(p, sp.Float(pp.getValue())
                                                      if pp.isSetValue() else sp.Integer(0))
                elif p in self.initial:
                    subs[self.sym[p]] = self.initial[p]
            subs.update({self.sym[c]: self.initial[c] for c in self.comps if c in self.initial})
            subs.update({self.sym[v]: e for v, e in self.assign.items()})
            subs[sp.Symbol("t")] = sp.Integer(0)
            self._init_subs = subs
        for _ in range(50):
            new = expr.xreplace(self._init_subs)
            if new == expr:
                break
            expr = new
        return expr

    def _species(self) -> None:
        net = self.net
        for sid, s in self.species.items():
            name = self.names.by_original[sid]
            kind = self.kind[sid]
            unit = "amount" if s.getHasOnlySubstanceUnits() else "concentration"
            comment = f"{unit} in {s.getCompartment()}"
            if kind == "derived":
                net.param(name, self.assign[sid], f"species {sid}: assignment rule (reads "
                                                   "solved species, so not an input)")
                net.outputs.append(name)                  # still a column of the output
            elif kind == "prescribed":
                value = self.assign[sid] if sid in self.assign else \
                    self._init_constant(self._initial(sid, s))
                why = "assignment rule" if sid in self.assign else \
                    ("boundary" if s.getBoundaryCondition() else "constant") + " species"
                net.add_species(name, prescribed=value, comment=f"{comment}; {why}")
                if sid in self.assign:
                    net.outputs.append(name)              # a column, as other tools show it
            else:
                net.add_species(name, init=self._init_constant(self._initial(sid, s)),
                                comment=comment)
        for pid, p in self.params.items():
            if pid in self.rate:
                init = self._init_constant(self._value(pid, p, p.getValue(), p.isSetValue()))
                net.add_species(self.names.by_original[pid], init=init,
                                comment=f"parameter {pid} with a rate rule")

    # ----- reactions ----------------------------------------------------------------------
    def _reactions(self) -> None:
        m = self.model
        local_count = Counter()
        for r in m.getListOfReactions():
            kl = r.getKineticLaw()
            if kl is not None:
                for p in _local_parameters(kl, m.getLevel()):
                    local_count[p.getId()] += 1
        self.laws = {}
        pending = []
        for r in m.getListOfReactions():
            rid = r.getId()
            kl = r.getKineticLaw()
            if kl is None or kl.getMath() is None:
                self.net.notes.append(f"reaction '{rid}' has no kinetic law; its rate is 0")
                self.laws[self.sym[rid]] = sp.Integer(0)
                continue
            local = {}
            for p in _local_parameters(kl, m.getLevel()):
                pid = p.getId()
                clash = local_count[pid] > 1 or pid in self.sym
                original = f"{rid}_{pid}" if clash else pid
                name = self.names.add(original, key=("local", rid, pid))
                if clash and name not in self.names.renamed:
                    self.names.renamed[name] = (f"{pid} (local parameter of reaction {rid})",
                                                "local parameter renamed per reaction")
                local[pid] = sp.Symbol(name)
                value = sp.Float(p.getValue()) if p.isSetValue() else sp.Integer(0)
                self.net.param(name, value, f"local parameter {pid} of reaction {rid}")
            law = self._convert(kl.getMath(), f"kinetic law of reaction '{rid}'", local)
            self.laws[self.sym[rid]] = law
            pending.append((r, law))
        for r, law in pending:
            self._reaction(r, law)

    def _reaction(self, r, law: sp.Expr) -> None:
        rid = r.getId()
        reactants, products = _side(r.getListOfReactants()), _side(r.getListOfProducts())
        net_change = Counter()
        for s, nu in reactants.items():
            net_change[s] -= nu
        for s, nu in products.items():
            net_change[s] += nu
        changed = {s: nu for s, nu in net_change.items() if nu != 0 and self.kind[s] == "state"
                   and not self.species[s].getBoundaryCondition()}
        mass_action = self._mass_action(rid, reactants, products, changed, law)
        referenced = rid in self.math.used
        if mass_action is not None:
            lhs, rhs, kf, kr = mass_action
            self.net.reaction(lhs, rhs, kf, kr, comment=f"reaction {rid}")
            if referenced:
                self.net.param(self.names.by_original[rid], law,
                               f"rate of reaction {rid} (read by other math)")
            return
        name = self.names.by_original[rid]
        self.net.param(name, law, f"rate of reaction {rid} (amount/time)")
        for s, nu in changed.items():
            self.net.add_flux(self.names.by_original[s],
                              sp.nsimplify(nu) * self.scale[s] * sp.Symbol(name), f"{rid}")

    def _mass_action(self, rid, reactants, products, changed, law):
        names = self.names.by_original
        for side in (reactants, products):
            for s, nu in side.items():
                if not (float(nu).is_integer() and nu > 0):
                    return None
        for s in reactants:
            if self.kind[s] not in ("state", "prescribed") or s in self.rate:
                return None
        for s in products:
            if self.kind[s] != "state" or s in self.rate:
                return None
        scales = {self.scale[s] for s in changed}
        if len(scales) > 1:
            return None
        # a species that is only a catalyst (same count both sides) is in `changed` not at all
        scale = scales.pop() if scales else sp.Integer(1)
        flux = law * scale
        species = self.netdsl_species

        def species_free(e):
            return not (self._expand(e).free_symbols & species) and not e.has(sp.zoo, sp.nan)

        def factor(e, side):
            prod = sp.Mul(*(self.sym[s] ** int(nu) for s, nu in side.items()))
            k = e / prod
            if species_free(k):
                return k
            if _depends_on(self._expand(k), species):      # cheap test before sp.cancel
                return None
            try:
                k = sp.cancel(k)
            except (sp.PolynomialError, TypeError, ValueError):
                return None
            return k if species_free(k) else None

        lhs = {names[s]: int(nu) for s, nu in reactants.items()}
        rhs = {names[s]: int(nu) for s, nu in products.items()}
        if not changed and not lhs and not rhs:
            return None
        kf = factor(flux, reactants)
        if kf is not None and _nonnegative(kf):
            return lhs, rhs, kf, None
        only_products = [s for s in products if s not in reactants]
        if not only_products or not reactants:
            return None
        forward = flux.xreplace({self.sym[s]: 0 for s in only_products})
        kf = factor(forward, reactants)
        if kf is None or not _nonnegative(kf):
            return None
        prodR = sp.Mul(*(self.sym[s] ** int(nu) for s, nu in reactants.items()))
        kr = factor(sp.expand(kf * prodR - flux), products)
        if kr is None or not _nonnegative(kr) or kr == 0:
            return None
        return lhs, rhs, kf, kr


def _depends_on(expr: sp.Expr, symbols: set) -> bool:
    """True if `expr` numerically changes with `symbols` (two random points agree otherwise)."""
    import random
    rng = random.Random(12345)
    free = list(expr.free_symbols)
    base = {x: sp.Float(rng.uniform(0.5, 2.0)) for x in free}
    other = dict(base)
    other.update({x: sp.Float(rng.uniform(0.5, 2.0)) for x in free if x in symbols})
    try:
        a, b = complex(expr.xreplace(base)), complex(expr.xreplace(other))
    except (TypeError, ValueError):
        return False
    if not all(map(lambda z: z == z and abs(z) != float("inf"), (a, b))):
        return False
    return abs(a - b) > 1e-9 * (abs(a) + abs(b) + 1e-300)


def _nonnegative(k: sp.Expr) -> bool:
    return not (k.is_Number and k < 0)


def _local_parameters(kl, level: int):
    if level >= 3:
        return [kl.getLocalParameter(i) for i in range(kl.getNumLocalParameters())]
    return [kl.getParameter(i) for i in range(kl.getNumParameters())]


def _side(refs) -> dict[str, float]:
    side: dict[str, float] = {}
    for sr in refs:
        nu = sr.getStoichiometry() if sr.isSetStoichiometry() else 1.0
        side[sr.getSpecies()] = side.get(sr.getSpecies(), 0.0) + nu
    return side


def sbml_to_net(path: str, doc: libsbml.SBMLDocument | None = None) -> str:
    """The `.net` text of the SBML model at `path` (a ModelError for what is not supported);
    `doc` is the document when already read."""
    doc = doc if doc is not None else read_document(path)
    return _Import(doc, str(path)).run()
