"""BioNetGen generated networks (`.net`: ``begin parameters``, ``functions``, ``species``,
``reactions``, ``groups``) -> netdsl `.net` text.

Every reaction is mass action: rate = (its rate field) x prod(reactant concentrations), the
rate field being an expression of parameters (symmetry factors such as ``0.5*kp`` are part of
it) or of functions, which may read groups (observables). ``Sat(kcat, Km)`` is
kcat x prod(reactants)/(Km + first reactant). A species written ``$A()`` is fixed (a
prescribed input at its initial value). Reactions whose rate reads species (through functions)
or that produce a fixed species are written as rate terms (``=> S [w = ...]``); the others as
netdsl mass-action reactions. Species names such as ``A(b!1).B(a!1)`` get identifiers through
the name map; groups become derived parameters and extra output columns named after them.
Expressions are read with libsbml's infix parser (BioNetGen's syntax: ``^``, ``ln``, ``if()``,
``&&``, comparisons; ``_pi`` and ``_e`` are the constants).

Parameters, functions and groups are separate namespaces, so a name is resolved by where it
stands: parameter values and species concentrations read parameters; a rate field reads
functions, then parameters; a function body reads groups, then parameters, then functions
(``f()`` is always the function). A line ending in a backslash continues on the next one;
blocks the network does not need (reaction rules, molecule types, observables, ...) are
skipped.
"""

from __future__ import annotations

import difflib
import re
from collections import Counter

import libsbml
import sympy as sp

from netdsl.errors import ModelError
from netdsl.formats.mathml import MathConverter
from netdsl.formats.names import NameMap
from netdsl.formats.netfile import NetFile, UnsupportedMath

BLOCK = re.compile(r"^\s*(begin|end)\s+([A-Za-z ]+?)\s*$", re.IGNORECASE)
RATE_LAWS = re.compile(r"^(Sat|MM|Hill|Arrhenius|FunctionProduct|Ele)\s*\((.*)\)\s*$")
CONSTANTS = {"_pi": sp.pi, "_e": sp.E}


def _logical_lines(text: str):
    """(first line number, text without its comment) of each line, a line ending in a
    backslash joined with the next."""
    pending, start = [], 0
    for number, raw in enumerate(text.splitlines(), 1):
        code = raw.split("#", 1)[0].rstrip()
        if not pending:
            start = number
        if code.endswith("\\"):
            pending.append(code[:-1])
            continue
        yield start, " ".join(pending + [code]).strip()
        pending = []
    if pending:
        yield start, " ".join(pending).strip()


class _Lines:
    def __init__(self, text: str, file: str):
        self.file = file
        self.blocks: dict[str, list[tuple[int, str]]] = {}
        current = None
        for number, line in _logical_lines(text):
            if not line:
                continue
            m = BLOCK.match(line)
            if m:
                kind, name = m.group(1).lower(), " ".join(m.group(2).lower().split())
                if kind == "begin":
                    if name == "model":
                        continue
                    current = name
                    self.blocks.setdefault(name, [])
                else:
                    current = None
                continue
            if current is not None:
                self.blocks[current].append((number, line))

    def error(self, line: int, message: str, hint: str | None = None) -> ModelError:
        return ModelError(message, file=self.file, line=line, hint=hint)


def _fields(line: str, named: int) -> list[str]:
    """The fields of a block line without its leading index (present when the line has more
    than ``named`` fields and the first is a number)."""
    f = line.split()
    return f[1:] if len(f) > named and f[0].isdigit() else f


class _Import:
    """One BioNetGen network read into a NetFile: names first (parameters, functions, species,
    groups: they may refer to each other), then values, species and reactions."""

    def __init__(self, src: _Lines):
        self.src = src
        self.names = NameMap()
        self.net = NetFile(self.names, source=src.file, fmt="BioNetGen", description=[
            "BioNetGen network: every reaction is mass action, rate field x prod(reactants)",
            "(symmetry factors are part of the rate field); groups are derived parameters and "
            "output columns"])
        self._note_ignored()
        self.params, self.functions = self._parameters(), self._functions()
        self.psym = self._symbols("parameter", "p", [n for _, n, _ in self.params])
        self.fsym = self._symbols("function", "f", [n for _, n, _ in self.functions])
        self.species = self._species()
        self.groups = self._groups()
        self.gsym = self._symbols("group", "G", [g for g, _ in self.groups])
        self.values = MathConverter({**CONSTANTS, **self.psym}, {}, calls={})
        self.rates = MathConverter({**CONSTANTS, **self.psym, **self.fsym}, {}, calls=self.fsym)
        self.bodies = MathConverter({**CONSTANTS, **self.fsym, **self.psym, **self.gsym}, {},
                                    calls=self.fsym)
        self.species_syms = {s["sym"] for s in self.species.values()}
        self.derived: dict[sp.Symbol, sp.Expr] = {self.gsym[g]: e for g, e in self.groups}
        self._note_clashes()

    def _symbols(self, kind: str, prefix: str, names: list[str]) -> dict[str, sp.Symbol]:
        """original name -> symbol of one namespace (its own netdsl names)."""
        return {n: sp.Symbol(self.names.add(n, prefix=prefix, key=(kind, n))) for n in names}

    def _note_clashes(self) -> None:
        """A note for each name of more than one namespace (each read where it stands)."""
        tables = {"parameter": self.psym, "function": self.fsym, "group": self.gsym}
        for name in sorted(set().union(*tables.values())):
            kinds = [k for k, table in tables.items() if name in table]
            if len(kinds) > 1:
                self.net.notes.append(
                    f"'{name}' names a {' and a '.join(kinds)} (here "
                    + ", ".join(f"{tables[k][name]}" for k in kinds) + "): values read "
                    "parameters, rate fields functions, function bodies groups first")

    def _note_ignored(self) -> None:
        ignored = sorted(b for b in self.src.blocks if b not in (
            "parameters", "functions", "species", "reactions", "groups"))
        if ignored:
            self.net.notes.append(
                "blocks not needed for the network were skipped: " + ", ".join(ignored)
                + (" (compartment volumes are taken as folded into the rate fields, as network "
                   "generation writes them)" if "compartments" in ignored else ""))

    # ----- names ----------------------------------------------------------------------------
    def _parameters(self) -> list[tuple[int, str, str]]:
        """(line, name, value text) of each parameter."""
        out = []
        for number, line in self.src.blocks.get("parameters", []):
            f = _fields(line, 2)
            if len(f) < 2:
                raise self.src.error(number, f"a parameter line is 'index name value' "
                                             f"(got {line!r})")
            out.append((number, f[0], " ".join(f[1:])))
        return out

    def _functions(self) -> list[tuple[int, str, str]]:
        """(line, name, body text) of each function (without arguments)."""
        out = []
        for number, line in self.src.blocks.get("functions", []):
            m = re.match(r"^([A-Za-z_]\w*)\s*\(\s*\)\s*(?:=\s*)?(.+)$",
                         " ".join(_fields(line, 0)))
            if not m:
                raise self.src.error(number, "a function line is 'index name() expression' "
                                             "(functions with arguments are not supported)")
            out.append((number, m.group(1), m.group(2)))
        return out

    def _species(self) -> dict[str, dict]:
        """index -> label, fixed ($), concentration text, line, name and symbol."""
        species: dict[str, dict] = {}
        for number, line in self.src.blocks["species"]:
            f = line.split()
            if len(f) < 2:
                raise self.src.error(number, f"a species line is 'index name concentration' "
                                             f"(got {line!r})")
            if len(f) == 2:
                f = [str(len(species) + 1)] + f
            index, label, conc = f[0], f[1], " ".join(f[2:])
            if not index.isdigit():
                raise self.src.error(number, f"species index {index!r} is not a number")
            clean = label.replace("$", "")
            name = self.names.add(clean, prefix="S", key=("species", index))
            species[index] = {"label": clean, "fixed": label.startswith("$") or "::$" in label,
                              "conc": conc, "line": number, "name": name,
                              "sym": sp.Symbol(name)}
        return species

    def _groups(self) -> list[tuple[str, sp.Expr]]:
        """(name, weighted sum of species) of each group."""
        groups = []
        for number, line in self.src.blocks.get("groups", []):
            f = _fields(line, 2)
            if len(f) < 1:
                continue
            gname, members = f[0], (f[1] if len(f) > 1 else "")
            total = sp.Integer(0)
            for item in filter(None, members.split(",")):
                total += self._group_weight(number, gname, item)
            groups.append((gname, total))
        return groups

    def _group_weight(self, number: int, gname: str, item: str) -> sp.Expr:
        """weight * species of one group member ``[weight*]index``."""
        weight, _, index = item.rpartition("*")
        if index not in self.species:
            raise self.src.error(number, f"group '{gname}' names species {index}, which is not "
                                         "in the species block")
        try:
            w = sp.nsimplify(float(weight)) if weight else sp.Integer(1)
        except ValueError:
            raise self.src.error(number, f"group '{gname}': weight {weight!r} is not a "
                                         "number") from None
        return w * self.species[index]["sym"]

    # ----- values ---------------------------------------------------------------------------
    def parse(self, text: str, number: int, what: str,
              math: MathConverter | None = None) -> sp.Expr:
        """The expression `text` (line `number`) read in the namespace of `math` (default:
        parameters only)."""
        ast = libsbml.parseL3Formula(text)
        if ast is None:
            raise self.src.error(number, f"cannot read the {what} {text!r}: "
                                         f"{libsbml.getLastParseL3Error().strip()}")
        math = math or self.values
        try:
            return math.convert(ast)
        except UnsupportedMath as err:
            raise self.src.error(number, f"{what} {text!r}: {err}",
                                 self._unknown_hint(str(err), math)) from None

    def _unknown_hint(self, message: str, math: MathConverter) -> str | None:
        """For an unknown name: the namespaces it stands in, or the nearest name it may mean."""
        m = re.match(r"unknown (identifier|function) '(.*)'$", message)
        if not m:
            return None
        name, call = m.group(2), m.group(1) == "function"
        where = {self.values: "parameters", self.rates: "functions and parameters",
                 self.bodies: "groups, parameters and functions"}[math]
        other = [kind for kind, table in (("a parameter", self.psym), ("a function", self.fsym),
                                          ("a group", self.gsym)) if name in table]
        if other:
            return f"'{name}' is {' and '.join(other)}; here only {where} are read"
        known = list(math.calls if call else math.symbols)
        close = difflib.get_close_matches(name, [k for k in known if k not in CONSTANTS], n=1,
                                          cutoff=0.6)
        return f"did you mean '{close[0]}'?" if close else f"this reads {where}"

    def reads_species(self, expr: sp.Expr) -> bool:
        """Whether expr depends on species, through functions and groups."""
        for _ in range(50):
            new = expr.xreplace(self.derived)
            if new == expr:
                break
            expr = new
        return bool(expr.free_symbols & self.species_syms)

    def write_values(self) -> None:
        """Parameters, functions and groups as parameters; groups also as output columns."""
        for number, name, value in self.params:
            self.net.param(self.psym[name].name,
                           self.parse(value, number, f"value of parameter '{name}'"))
        for number, name, body in self.functions:
            expr = self.parse(body, number, f"function '{name}'", self.bodies)
            self.derived[self.fsym[name]] = expr
            self.net.param(self.fsym[name].name, expr, f"function {name}()")
        for gname, total in self.groups:
            self.net.param(self.gsym[gname].name, total, f"group {gname}")
        self.net.outputs = [self.gsym[g].name for g, _ in self.groups]

    def write_species(self) -> None:
        for s in self.species.values():
            init = self.parse(s["conc"], s["line"], f"concentration of species '{s['label']}'")
            comment = s["label"] if s["label"] != s["name"] else None
            if s["fixed"]:
                self.net.add_species(s["name"], prescribed=init,
                                     comment=(comment + "; " if comment else "") + "fixed ($)")
            else:
                self.net.add_species(s["name"], init=init, comment=comment)

    # ----- reactions ------------------------------------------------------------------------
    def _side(self, number: int, index: str, side: str) -> Counter:
        """species index -> count of one side ``i,j,...`` (0: none)."""
        items = Counter()
        for item in side.split(","):
            if item == "0" or not item:
                continue
            if item not in self.species:
                raise self.src.error(number, f"reaction {index} names species {item}, which is "
                                             "not in the species block")
            items[item] += 1
        return items

    def _rate(self, number: int, index: str, rate: str, reactants: Counter) -> sp.Expr:
        """The rate field: an expression, or Sat(kcat, Km) = kcat / (Km + first reactant)."""
        law = RATE_LAWS.match(rate)
        if not law:
            return self.parse(rate, number, f"rate of reaction {index}", self.rates)
        kind, args = law.group(1), [a.strip() for a in law.group(2).split(",")]
        if kind != "Sat" or len(args) != 2 or not reactants:
            raise self.src.error(number, f"reaction {index}: rate law {kind}() is not supported "
                                         "(use an elementary rate or a function)")
        k = self.parse(args[0], number, "rate constant", self.rates)
        first = self.species[next(iter(reactants))]["sym"]
        return k * (1 / (self.parse(args[1], number, "Km", self.rates) + first))

    def write_reaction(self, number: int, line: str) -> None:
        """A netdsl mass-action reaction, or rate terms when the rate reads species, the
        reaction produces a fixed species or its rate is a negative number."""
        f = line.split()
        if len(f) < 4:
            raise self.src.error(number, f"a reaction line is 'index reactants products rate' "
                                         f"(got {line!r})")
        index, rate = f[0], " ".join(f[3:])
        reactants, products = (self._side(number, index, side) for side in (f[1], f[2]))
        k = self._rate(number, index, rate, reactants)
        label = f"reaction {index}"
        species = self.species
        fixed_product = any(species[i]["fixed"] for i in products)
        if not self.reads_species(k) and not fixed_product and not (k.is_Number and k < 0):
            self.net.reaction({species[i]["name"]: nu for i, nu in reactants.items()},
                              {species[i]["name"]: nu for i, nu in products.items()}, k,
                              comment=label)
            return
        flux = k * sp.Mul(*(species[i]["sym"] ** nu for i, nu in reactants.items()))
        change = Counter()
        for i, nu in reactants.items():
            change[i] -= nu
        for i, nu in products.items():
            change[i] += nu
        for i, nu in change.items():
            if nu and not species[i]["fixed"]:
                self.net.add_flux(species[i]["name"], nu * flux, label)


def bionetgen_to_net(path: str) -> str:
    """The `.net` text of the BioNetGen network at ``path``."""
    from netdsl.language.source import read_utf8
    file = str(path)
    text = read_utf8(file)
    src = _Lines(text, file)
    for name in ("species", "reactions"):
        if name not in src.blocks:
            raise ModelError(f"a BioNetGen network needs a 'begin {name}' block (this looks "
                             "like a BNGL model, not a generated network)", file=file,
                             hint="run generate_network() in BioNetGen and import the .net "
                                  "file it writes")
    net = _Import(src)
    net.write_values()
    net.write_species()
    for number, line in src.blocks["reactions"]:
        net.write_reaction(number, line)
    return net.net.text()
