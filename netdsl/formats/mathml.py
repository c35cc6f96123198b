"""libsbml ASTs (MathML) <-> sympy, through the AST node types (no string surgery).

Import: piecewise and comparisons become the language's ``step`` (Step(x) = 1 for x > 0, else
0): ``a > b`` -> step(a - b), ``a >= b`` -> 1 - step(b - a), ``and`` -> product, ``or`` -> 1 -
prod(1 - c), ``not`` -> 1 - c, and piecewise(v1, c1, ..., otherwise) -> c1 v1 + (1 - c1)(...).
The common shapes piecewise(a, a > 0, 0), piecewise(a, a > b, b) and piecewise(1, x > 0, 0) are
recognised as pos(a), max(a, b) and step(x). Function definitions are expanded at the call.
Export: pos, step, min, max (and the Hill functions' clamp) are written as MathML piecewise.
"""

from __future__ import annotations

import libsbml
import sympy as sp

from netdsl.formats.netfile import UnsupportedMath
from netdsl.network.functions import Hill, Pos, Step, hill_B

A = libsbml
_UNARY = {
    A.AST_FUNCTION_EXP: sp.exp, A.AST_FUNCTION_LN: sp.log, A.AST_FUNCTION_ABS: sp.Abs,
    A.AST_FUNCTION_SIN: sp.sin, A.AST_FUNCTION_COS: sp.cos, A.AST_FUNCTION_TAN: sp.tan,
    A.AST_FUNCTION_TANH: sp.tanh,
    A.AST_FUNCTION_SEC: lambda x: 1 / sp.cos(x), A.AST_FUNCTION_CSC: lambda x: 1 / sp.sin(x),
    A.AST_FUNCTION_COT: lambda x: sp.cos(x) / sp.sin(x),
    A.AST_FUNCTION_SINH: lambda x: (sp.exp(x) - sp.exp(-x)) / 2,
    A.AST_FUNCTION_COSH: lambda x: (sp.exp(x) + sp.exp(-x)) / 2,
    A.AST_FUNCTION_SECH: lambda x: 2 / (sp.exp(x) + sp.exp(-x)),
    A.AST_FUNCTION_CSCH: lambda x: 2 / (sp.exp(x) - sp.exp(-x)),
    A.AST_FUNCTION_COTH: lambda x: (sp.exp(x) + sp.exp(-x)) / (sp.exp(x) - sp.exp(-x)),
    A.AST_FUNCTION_ARCSINH: lambda x: sp.log(x + sp.sqrt(x**2 + 1)),
    A.AST_FUNCTION_ARCCOSH: lambda x: sp.log(x + sp.sqrt(x**2 - 1)),
    A.AST_FUNCTION_ARCTANH: lambda x: sp.log((1 + x) / (1 - x)) / 2,
}
_UNSUPPORTED = {
    A.AST_FUNCTION_DELAY: "delay", A.AST_FUNCTION_RATE_OF: "rateOf",
    A.AST_FUNCTION_FLOOR: "floor", A.AST_FUNCTION_CEILING: "ceiling",
    A.AST_FUNCTION_FACTORIAL: "factorial", A.AST_FUNCTION_QUOTIENT: "quotient",
    A.AST_FUNCTION_REM: "rem", A.AST_FUNCTION_ARCSIN: "arcsin", A.AST_FUNCTION_ARCCOS: "arccos",
    A.AST_FUNCTION_ARCTAN: "arctan", A.AST_FUNCTION_ARCSEC: "arcsec",
    A.AST_FUNCTION_ARCCSC: "arccsc", A.AST_FUNCTION_ARCCOT: "arccot",
    A.AST_FUNCTION_ARCSECH: "arcsech", A.AST_FUNCTION_ARCCSCH: "arccsch",
    A.AST_FUNCTION_ARCCOTH: "arccoth", A.AST_LOGICAL_IMPLIES: "implies",
}
_RELATIONAL = (A.AST_RELATIONAL_GT, A.AST_RELATIONAL_GEQ, A.AST_RELATIONAL_LT,
               A.AST_RELATIONAL_LEQ, A.AST_RELATIONAL_EQ, A.AST_RELATIONAL_NEQ)
AVOGADRO = 6.02214076e23


_CONSTANTS = {A.AST_NAME_AVOGADRO: sp.Float(AVOGADRO), A.AST_CONSTANT_E: sp.E,
              A.AST_CONSTANT_PI: sp.pi, A.AST_CONSTANT_TRUE: sp.Integer(1),
              A.AST_CONSTANT_FALSE: sp.Integer(0)}


def _arithmetic(t, kids, conv) -> sp.Expr | None:
    """Operators and elementary functions of the converted children; None for other nodes."""
    if t == A.AST_PLUS:
        return sp.Add(*(conv(k) for k in kids))
    if t == A.AST_TIMES:
        return sp.Mul(*(conv(k) for k in kids))
    if t == A.AST_MINUS:
        return -conv(kids[0]) if len(kids) == 1 else conv(kids[0]) - conv(kids[1])
    if t == A.AST_DIVIDE:
        return conv(kids[0]) / conv(kids[1])
    if t in (A.AST_POWER, A.AST_FUNCTION_POWER):
        return conv(kids[0]) ** conv(kids[1])
    if t in _UNARY:
        return _UNARY[t](conv(kids[0]))
    if t == A.AST_FUNCTION_LOG:
        if len(kids) == 1:
            return sp.log(conv(kids[0])) / sp.log(10)
        return sp.log(conv(kids[1])) / sp.log(conv(kids[0]))
    if t == A.AST_FUNCTION_ROOT:
        if len(kids) == 1:
            return sp.sqrt(conv(kids[0]))
        return conv(kids[1]) ** (1 / conv(kids[0]))
    if t == A.AST_FUNCTION_MAX:
        return sp.Max(*(conv(k) for k in kids))
    if t == A.AST_FUNCTION_MIN:
        return sp.Min(*(conv(k) for k in kids))
    return None


def _gt(a, b):
    return Step(a - b)


def _geq(a, b):
    return 1 - Step(b - a)


class MathConverter:
    """Converts ASTs to sympy; `symbols` maps SBML ids to expressions, `functions` holds the
    function definitions (id -> lambda AST), `calls` the values of calls without arguments
    ``f()`` (default: `symbols`, so ``f()`` is ``f``); `used` collects the ids read."""

    def __init__(self, symbols: dict[str, sp.Expr], functions: dict[str, libsbml.ASTNode],
                 time: sp.Expr = sp.Symbol("t"), calls: dict[str, sp.Expr] | None = None):
        self.symbols, self.functions, self.time = symbols, functions, time
        self.calls = symbols if calls is None else calls
        self.used: set[str] = set()

    def convert(self, node, local: dict[str, sp.Expr] | None = None, depth: int = 0) -> sp.Expr:
        """The sympy expression of AST ``node``; ``local`` binds a function's arguments."""
        if node is None:
            raise UnsupportedMath("missing math")
        if depth > 200:
            raise UnsupportedMath("expression nested too deeply (recursive function?)")
        local = local or {}
        t = node.getType()
        leaf = self._leaf(node, t, local)
        if leaf is not None:
            return leaf
        kids = [node.getChild(i) for i in range(node.getNumChildren())]
        conv = lambda n: self.convert(n, local, depth + 1)  # noqa: E731
        for part in (_arithmetic, self._logical):
            out = part(t, kids, conv)
            if out is not None:
                return out
        if t == A.AST_FUNCTION:
            return self._call(node.getName(), [conv(k) for k in kids], depth)
        if t in _UNSUPPORTED:
            raise UnsupportedMath(f"'{_UNSUPPORTED[t]}'")
        raise UnsupportedMath(f"MathML element '{node.getName() or libsbml.formulaToL3String(node)}'")

    def _leaf(self, node, t, local: dict[str, sp.Expr]) -> sp.Expr | None:
        """A number, name or constant; None for other nodes."""
        if t == A.AST_INTEGER:
            return sp.Integer(node.getInteger())
        if t in (A.AST_REAL, A.AST_REAL_E):
            value = node.getReal()
            if value != value or value in (float("inf"), float("-inf")):
                raise UnsupportedMath(f"non-finite number {value}")
            return sp.Float(value)
        if t == A.AST_RATIONAL:
            return sp.Rational(node.getNumerator(), node.getDenominator())
        if t == A.AST_NAME:
            name = node.getName()
            if name in local:
                return local[name]
            if name not in self.symbols:
                raise UnsupportedMath(f"unknown identifier '{name}'")
            self.used.add(name)
            return self.symbols[name]
        if t == A.AST_NAME_TIME:
            return self.time
        return _CONSTANTS.get(t)

    def _logical(self, t, kids, conv) -> sp.Expr | None:
        """piecewise, comparisons and Boolean operators as step expressions; None for others."""
        if t == A.AST_FUNCTION_PIECEWISE:
            return self._piecewise(kids, conv)
        if t in _RELATIONAL:
            return self._relational(t, [conv(k) for k in kids])
        if t == A.AST_LOGICAL_AND:
            return sp.Mul(*(conv(k) for k in kids))
        if t == A.AST_LOGICAL_OR:
            return 1 - sp.Mul(*(1 - conv(k) for k in kids))
        if t == A.AST_LOGICAL_NOT:
            return 1 - conv(kids[0])
        if t == A.AST_LOGICAL_XOR:
            result = sp.Integer(0)
            for k in kids:
                c = conv(k)
                result = result + c - 2 * result * c
            return result
        return None

    def _call(self, name: str, args: list[sp.Expr], depth: int) -> sp.Expr:
        if name == "if" and name not in self.functions and len(args) == 3:   # BioNetGen's if()
            c = args[0]
            return c * args[1] + (1 - c) * args[2]
        if name not in self.functions and not args and name in self.calls:    # f() = f
            self.used.add(name)
            return self.calls[name]
        if name not in self.functions:
            raise UnsupportedMath(f"unknown function '{name}'")
        lam = self.functions[name]
        nb = lam.getNumBvars()
        if nb != len(args):
            raise UnsupportedMath(f"function '{name}' takes {nb} arguments, got {len(args)}")
        bvars = [lam.getChild(i).getName() for i in range(nb)]
        body = lam.getChild(lam.getNumChildren() - 1)
        return self.convert(body, dict(zip(bvars, args)), depth + 1)

    def _relational(self, t, args: list[sp.Expr]) -> sp.Expr:
        if len(args) != 2:
            result = sp.Integer(1)
            for a, b in zip(args, args[1:]):
                result *= self._relational(t, [a, b])
            return result
        a, b = args
        if t == A.AST_RELATIONAL_GT:
            return _gt(a, b)
        if t == A.AST_RELATIONAL_GEQ:
            return _geq(a, b)
        if t == A.AST_RELATIONAL_LT:
            return _gt(b, a)
        if t == A.AST_RELATIONAL_LEQ:
            return _geq(b, a)
        eq = _geq(a, b) * _geq(b, a)
        return eq if t == A.AST_RELATIONAL_EQ else 1 - eq

    def _piecewise(self, kids, conv) -> sp.Expr:
        pieces = [(kids[i], kids[i + 1]) for i in range(0, len(kids) - 1, 2)]
        otherwise = conv(kids[-1]) if len(kids) % 2 == 1 else sp.Integer(0)
        if len(pieces) == 1:
            shape = self._shape(pieces[0], otherwise, conv)
            if shape is not None:
                return shape
        result = otherwise
        for value, cond in reversed(pieces):
            c = conv(cond)
            result = c * conv(value) + (1 - c) * result
        return result

    def _shape(self, piece, otherwise, conv):
        """pos / max / min / step written as a one-piece piecewise."""
        value_node, cond = piece
        t = cond.getType()
        if t not in _RELATIONAL[:4] or cond.getNumChildren() != 2:
            return None
        value = conv(value_node)
        lhs, rhs = conv(cond.getChild(0)), conv(cond.getChild(1))
        if t in (A.AST_RELATIONAL_LT, A.AST_RELATIONAL_LEQ):
            lhs, rhs = rhs, lhs                      # now "lhs > rhs"
        if value == lhs and otherwise == rhs:         # piecewise(a, a > b, b) = max(a, b)
            return Pos(lhs) if rhs == 0 else sp.Max(lhs, rhs)
        if value == rhs and otherwise == lhs:         # piecewise(b, a > b, a) = min(a, b)
            return sp.Min(lhs, rhs)
        if value == 1 and otherwise == 0 and rhs == 0 and t in (A.AST_RELATIONAL_GT,
                                                                A.AST_RELATIONAL_LT):
            return Step(lhs)
        return None


# ----- sympy -> AST (export) ----------------------------------------------------------------
def _node(type_, *children) -> libsbml.ASTNode:
    n = libsbml.ASTNode(type_)
    for c in children:
        n.addChild(c)
    return n


def _number(value) -> libsbml.ASTNode:
    value = sp.sympify(value)
    if value.is_Integer:
        n = libsbml.ASTNode(A.AST_INTEGER)
        n.setValue(int(value))
        return n
    if value.is_Rational:
        n = libsbml.ASTNode(A.AST_RATIONAL)
        n.setValue(int(value.p), int(value.q))
        return n
    n = libsbml.ASTNode(A.AST_REAL)
    n.setValue(float(value))
    return n


def _name(name: str) -> libsbml.ASTNode:
    n = libsbml.ASTNode(A.AST_NAME)
    n.setName(name)
    return n


def _piece(value, cond, otherwise) -> libsbml.ASTNode:
    return _node(A.AST_FUNCTION_PIECEWISE, value, cond, otherwise)


def to_ast(expr, names: dict[str, str] | None = None, time: str = "t") -> libsbml.ASTNode:
    """A sympy expression as a libsbml AST; `names` renames symbols; symbol `time` is csymbol
    time; pos/step/min/max and the normalized Hill function are written out (piecewise)."""
    names = names or {}
    rec = lambda e: to_ast(e, names, time)  # noqa: E731
    expr = sp.sympify(expr)
    for part in (_atom_ast, _arithmetic_ast, _function_ast):
        out = part(expr, names, time, rec)
        if out is not None:
            return out
    raise UnsupportedMath(f"cannot write {type(expr).__name__} as MathML")


def _atom_ast(expr, names: dict[str, str], time: str, rec) -> libsbml.ASTNode | None:
    """Numbers, e, pi and symbols (``time`` as csymbol time); None for other expressions."""
    if expr.is_Number:
        if expr.is_negative:
            return _node(A.AST_MINUS, _number(-expr))
        return _number(expr)
    if expr is sp.E:
        return libsbml.ASTNode(A.AST_CONSTANT_E)
    if expr is sp.pi:
        return libsbml.ASTNode(A.AST_CONSTANT_PI)
    if expr.is_Symbol:
        if expr.name == time:
            n = libsbml.ASTNode(A.AST_NAME_TIME)
            n.setName("time")
            return n
        return _name(names.get(expr.name, expr.name))
    return None


def _arithmetic_ast(expr, names, time, rec) -> libsbml.ASTNode | None:
    """Sums, products (quotients, negation) and powers; None for other expressions."""
    if expr.is_Add:
        return _node(A.AST_PLUS, *(rec(a) for a in expr.args))
    if expr.is_Mul:
        num, den = sp.fraction(expr)
        if den != 1:
            return _node(A.AST_DIVIDE, rec(num), rec(den))
        args = list(expr.args)
        if args[0] == -1:
            return _node(A.AST_MINUS, rec(sp.Mul(*args[1:])))
        return _node(A.AST_TIMES, *(rec(a) for a in args))
    if expr.is_Pow:
        base, exp = expr.args
        if exp == sp.Rational(1, 2):
            return _node(A.AST_FUNCTION_ROOT, rec(base))
        if exp.is_Number and exp.is_negative:
            return _node(A.AST_DIVIDE, _number(1), rec(base ** (-exp)))
        return _node(A.AST_POWER, rec(base), rec(exp))
    return None


_SIMPLE = {sp.exp: A.AST_FUNCTION_EXP, sp.log: A.AST_FUNCTION_LN, sp.Abs: A.AST_FUNCTION_ABS,
           sp.sin: A.AST_FUNCTION_SIN, sp.cos: A.AST_FUNCTION_COS, sp.tan: A.AST_FUNCTION_TAN,
           sp.tanh: A.AST_FUNCTION_TANH}


def _function_ast(expr, names, time, rec) -> libsbml.ASTNode | None:
    """Elementary functions, and pos, step, min, max, Hill and Piecewise written out."""
    for cls, t in _SIMPLE.items():
        if isinstance(expr, cls):
            return _node(t, rec(expr.args[0]))
    if isinstance(expr, (Pos, Step)):
        x = expr.args[0]
        value = rec(x) if isinstance(expr, Pos) else _number(1)
        return _piece(value, _node(A.AST_RELATIONAL_GT, rec(x), _number(0)), _number(0))
    if isinstance(expr, (sp.Max, sp.Min)):
        args = list(expr.args)
        rel = A.AST_RELATIONAL_GT if isinstance(expr, sp.Max) else A.AST_RELATIONAL_LT
        prev = rec(args[0])
        for b in args[1:]:
            bn = rec(b)
            prev = _piece(prev.deepCopy(), _node(rel, prev, bn.deepCopy()), bn)
        return prev
    if isinstance(expr, Hill):
        c, n, ec50 = expr.args
        B = hill_B(n, ec50)
        cn = Pos(c) ** n
        return rec(B * cn / (B - 1 + cn))
    if isinstance(expr, sp.Piecewise):
        result = _number(0)
        for value, cond in reversed(expr.args):
            result = _piece(rec(value), _condition(cond, rec), result) if cond is not sp.true \
                else rec(value)
        return result
    return None


def _condition(cond, rec) -> libsbml.ASTNode:
    kinds = {sp.StrictGreaterThan: A.AST_RELATIONAL_GT, sp.GreaterThan: A.AST_RELATIONAL_GEQ,
             sp.StrictLessThan: A.AST_RELATIONAL_LT, sp.LessThan: A.AST_RELATIONAL_LEQ,
             sp.Eq: A.AST_RELATIONAL_EQ, sp.Ne: A.AST_RELATIONAL_NEQ}
    for cls, t in kinds.items():
        if isinstance(cond, cls):
            return _node(t, rec(cond.args[0]), rec(cond.args[1]))
    if isinstance(cond, sp.And):
        return _node(A.AST_LOGICAL_AND, *(_condition(c, rec) for c in cond.args))
    if isinstance(cond, sp.Or):
        return _node(A.AST_LOGICAL_OR, *(_condition(c, rec) for c in cond.args))
    if isinstance(cond, sp.Not):
        return _node(A.AST_LOGICAL_NOT, _condition(cond.args[0], rec))
    raise UnsupportedMath(f"cannot write condition {cond} as MathML")
