"""`.net` text -> `Network`: a lark Interpreter over the statements of the grammar.

Expressions and syntax errors live in `netdsl.language.expressions`.
"""

from __future__ import annotations

import re
from pathlib import Path

import lark
import sympy as sp

from netdsl.errors import Location, ModelError
from netdsl.language.expressions import CONSTANTS, expression, parse_tree
from netdsl.language.source import read_utf8
from netdsl.network.model import Network

SPECIES_ATTRIBUTES = ("init", "D", "kH", "prescribed")
REACTION_OPTIONS = ("combinatoric",)

BIONETGEN = re.compile(r"^\s*begin\s+(parameters|species|reactions|groups|model)\b",
                       re.MULTILINE | re.IGNORECASE)


class _Builder(lark.visitors.Interpreter):
    """Walks the parse tree and fills a Network, remembering each statement's location."""

    def __init__(self, network: Network, lines: list[str]):
        self.net, self.lines = network, lines

    def _declared(self, name, loc: Location) -> str:
        """A declared name; 'pi' is the constant and cannot be redefined."""
        if str(name) in CONSTANTS:
            raise loc.error(f"'{name}' is a built-in constant and cannot be declared",
                            hint="choose another name")
        return str(name)

    def _loc(self, item) -> Location:
        line = getattr(item, "line", None) or getattr(getattr(item, "meta", None), "line", None)
        column = getattr(item, "column", None)
        if column is None and hasattr(item, "meta"):
            column = getattr(item.meta, "column", None)
        text = self.lines[line - 1] if line and line <= len(self.lines) else None
        return Location(self.net.file, line, column, text)

    def _options(self, tree, allowed) -> dict[str, tuple[sp.Expr, Location]]:
        result = {}
        if tree is None:
            return result
        for opt in tree.children:
            key_token, value = opt.children
            key = str(key_token)
            loc = self._loc(key_token)
            if key not in allowed:
                raise loc.error(f"unknown option '{key}'", hint=f"allowed here: {', '.join(allowed)}")
            if key in result:
                raise loc.error(f"option '{key}' given twice")
            result[key] = (expression(value, loc), loc)
        return result

    def species_decl(self, tree):
        for item in tree.children:
            name = item.children[0]
            opts = self._options(item.children[1] if len(item.children) > 1 else None,
                                 SPECIES_ATTRIBUTES)
            self.net.add_species(self._declared(name, self._loc(name)), loc=self._loc(name),
                                 **{k: v for k, (v, _) in opts.items()})

    def param_decl(self, tree):
        name, value = tree.children
        loc = self._loc(name)
        expr = expression(value, loc)
        if expr.has(sp.zoo, sp.oo, -sp.oo, sp.nan):
            what = "undefined" if expr.has(sp.nan) else "infinite"
            raise loc.error(f"parameter '{name}' is {what}, not a finite number",
                            hint="a division by zero or log(0)? every parameter must have a "
                                 "finite value")
        self.net.add_parameter(self._declared(name, loc), expr, loc=loc)

    def field_decl(self, tree):
        name, value = tree.children
        loc = self._loc(name)
        self.net.add_field(self._declared(name, loc), expression(value, loc), loc=loc)

    def defaults_decl(self, tree):
        opts = self._options(tree, ("n", "EC50", "w", "kH"))
        self.net.set_defaults(self._loc(tree), **{k: v for k, (v, _) in opts.items()})

    def reaction(self, tree):
        left, arrow, right, *rest = tree.children
        loc = self._loc(tree)
        options = rest.pop() if rest and isinstance(rest[-1], lark.Tree) and \
            rest[-1].data == "options" else None
        rates = [expression(r, loc) for r in rest]
        reversible = str(arrow) == "<->"
        if reversible and len(rates) != 2:
            raise self._loc(arrow).error("a reversible reaction '<->' needs two rates",
                                         hint="write '@ k_forward, k_reverse'")
        if not reversible and len(rates) != 1:
            raise self._loc(arrow).error("an irreversible reaction '->' takes one rate",
                                         hint="use '<->' for a reversible reaction")
        opts = self._options(options, REACTION_OPTIONS)
        combinatoric = False
        if "combinatoric" in opts:
            value, oloc = opts["combinatoric"]
            if value not in (0, 1):
                raise oloc.error("combinatoric takes 0 or 1")
            combinatoric = bool(value)
        reactants, products = self._side(left), self._side(right)
        if not reactants and not products:
            raise loc.error("a reaction needs at least one species")
        self.net.add_reaction(reactants, products, rates[0], rates[1] if reversible else None,
                              combinatoric=combinatoric, loc=loc)

    def _side(self, tree) -> dict[str, int]:
        side: dict[str, int] = {}
        for term in tree.children:
            *coef, name = term.children
            nu = 1
            if coef:
                value = float(coef[0])
                if not (value.is_integer() and value > 0):
                    raise self._loc(coef[0]).error(
                        f"stoichiometric coefficient must be a positive integer (got {coef[0]})")
                nu = int(value)
            side[str(name)] = side.get(str(name), 0) + nu
        return side

    def rule(self, tree):
        children = list(tree.children)
        options = children.pop() if isinstance(children[-1], lark.Tree) and \
            children[-1].data == "options" else None
        target = children.pop()
        logic = _logic(children[0]) if children else None
        opts = self._options(options, ("n", "EC50", "w"))
        self.net.add_rule(logic, str(target), loc=self._loc(tree),
                          **{k: v for k, (v, _) in opts.items()})


def _logic(tree):
    if isinstance(tree, lark.Token):
        return ("var", str(tree))
    kind = {"l_var": "var", "l_not": "not", "l_and": "and", "l_or": "or"}[tree.data]
    if kind == "var":
        return ("var", str(tree.children[0]))
    return (kind, *(_logic(c) for c in tree.children))


def parse_network(text: str, file: str = "<string>", name: str | None = None) -> Network:
    """Parse `.net` text into a Network (structure only; `to_ode_system` checks semantics)."""
    match = BIONETGEN.search(text)
    if match:
        line = text[:match.start()].count("\n") + 1
        raise ModelError("this looks like a BioNetGen .net file ('begin "
                         f"{match.group(1)}' block), not a netdsl network",
                         file=file, line=line, column=1,
                         source_line=text.splitlines()[line - 1],
                         hint="netdsl reads its own .net language (see the README's language "
                              "reference); translate the reactions, e.g. 'A + B -> C @ k'")
    bad = text.find("\ufffd")         # what a reader decoding with errors="replace" leaves
    if bad >= 0:
        line = text.count("\n", 0, bad) + 1
        column = bad - (text.rfind("\n", 0, bad) + 1) + 1
        raise ModelError("the file is not UTF-8 text (bytes that cannot be decoded)", file=file,
                         line=line, column=column,
                         source_line=text.splitlines()[line - 1] if text.strip() else None,
                         hint="save the file as UTF-8 (plain ASCII is UTF-8)")
    if not text.endswith("\n"):
        text += "\n"
    net = Network(name=name or Path(file).stem, file=file)
    try:
        _Builder(net, text.splitlines()).visit(parse_tree(text, file))
    except RecursionError:
        raise ModelError("an expression is nested too deeply", file=file) from None
    return net


def load_network(path: str | Path) -> Network:
    """Read and parse a `.net` file."""
    path = Path(path)
    text = read_utf8(path)
    return parse_network(text, file=str(path), name=path.stem)
