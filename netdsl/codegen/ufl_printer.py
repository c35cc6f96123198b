"""Print a system's rates and Jacobian as UFL expressions (for finite-element backends).

``ufl_source(system, derivatives)`` is the text of a small Python module that imports only ufl:

    rates(c, x, p)     -> [ns] UFL expressions of dc/dt (1/year)
    jacobian(c, x, p)  -> [ns][ns] d rates / d c (None for a structural zero)

c, x and p are sequences of UFL operands (e.g. components of a P1 vector Function and of a
vector Constant) in the order of ``system.states``, ``system.inputs`` and ``system.params``.
Prescribed inputs are columns of x like every other input. The Jacobian is the same sympy
derivative the numba kernels evaluate (no UFL differentiation): Hill'(c) is written so that it
stays finite at c = 0 for n >= 1, where differentiating c^n would not. Special functions are
UFL helpers defined in the module's preamble; sympy.cse shares subexpressions; ``load_ufl``
imports the text through the code cache and returns (rates, jacobian).
"""

from __future__ import annotations

from functools import partialmethod

import sympy as sp
from sympy.printing.pycode import _known_constants_math, _known_functions, _known_functions_math

from netdsl.codegen import cache
from netdsl.codegen.derive import Derivatives
from netdsl.codegen.printing import NamedPrinter, cse_code, loads, symbol_names
from netdsl.errors import NetdslError
from netdsl.network.odesystem import OdeSystem

PREAMBLE = '''import ufl


def Pos(x):
    """max(x, 0)."""
    return ufl.conditional(ufl.gt(x, 0.0), x, 0.0)


def Step(x):
    """1 for x > 0, else 0."""
    return ufl.conditional(ufl.gt(x, 0.0), 1.0, 0.0)


def Hill(c, n, ec50):
    """Normalized Hill activation of max(c, 0): f(0) = 0, f(EC50) = 1/2, f(1) = 1."""
    en = ec50**n
    b = (en - 1.0) / (2.0 * en - 1.0)
    cn = ufl.max_value(c, 0.0)**n
    return ufl.conditional(ufl.gt(c, 0.0), b * cn / (b - 1.0 + cn), 0.0)


def HillDc(c, n, ec50):
    """d Hill / dc, 0 for c <= 0 (no division by c)."""
    en = ec50**n
    b = (en - 1.0) / (2.0 * en - 1.0)
    cp = ufl.max_value(c, 1e-300)
    d = b - 1.0 + cp**n
    return ufl.conditional(ufl.gt(c, 0.0), b * n * (b - 1.0) * cp**(n - 1.0) / (d * d), 0.0)
'''

_FUNCTIONS = {"exp": "ufl.exp", "log": "ufl.ln", "sqrt": "ufl.sqrt", "sin": "ufl.sin",
              "cos": "ufl.cos", "tan": "ufl.tan", "asin": "ufl.asin", "acos": "ufl.acos",
              "atan": "ufl.atan", "sinh": "ufl.sinh", "cosh": "ufl.cosh", "tanh": "ufl.tanh",
              "erf": "ufl.erf", "Abs": "abs", "sign": "ufl.sign"}
_RELATIONS = {"<": "ufl.lt", "<=": "ufl.le", ">": "ufl.gt", ">=": "ufl.ge", "==": "ufl.eq",
              "!=": "ufl.ne"}


class UFLPrinter(NamedPrinter):
    """Python source building UFL expressions: conditionals instead of if/else, ufl math."""

    def __init__(self, names: dict[sp.Symbol, str]):
        super().__init__(names, strict=False)

    _print_NumberSymbol = NamedPrinter._print_Rational

    def _print_Pow(self, expr, rational=False):
        base, exp = expr.args
        if exp == sp.Rational(1, 2):
            return f"ufl.sqrt({self._print(base)})"
        if exp.is_Integer and int(exp) < 0:
            return f"1.0/({self.parenthesize(base, 200)}**{-int(exp)})"
        power = int(exp) if exp.is_Integer else self._print(exp)
        return f"{self.parenthesize(base, 200)}**({power})"

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name not in _FUNCTIONS:
            raise NetdslError(f"no UFL equivalent of the function {name}")
        return f"{_FUNCTIONS[name]}({', '.join(self._print(a) for a in expr.args)})"

    def _print_fold(self, expr, ufl_name):
        """f(f(a, b), c) for an n-ary Max, Min, And or Or (UFL's are binary)."""
        text, *rest = (self._print(a) for a in expr.args)
        for a in rest:
            text = f"{ufl_name}({text}, {a})"
        return text

    _print_Max = partialmethod(_print_fold, ufl_name="ufl.max_value")
    _print_Min = partialmethod(_print_fold, ufl_name="ufl.min_value")
    _print_And = partialmethod(_print_fold, ufl_name="ufl.And")
    _print_Or = partialmethod(_print_fold, ufl_name="ufl.Or")

    def _print_Relational(self, expr):
        return f"{_RELATIONS[expr.rel_op]}({self._print(expr.lhs)}, {self._print(expr.rhs)})"

    def _print_Not(self, expr):
        return f"ufl.Not({self._print(expr.args[0])})"

    def _print_Piecewise(self, expr):
        *pieces, (last, cond) = expr.args
        if cond != sp.true:
            raise NetdslError(f"Piecewise without an otherwise branch has no UFL form: {expr}")
        text = self._print(last)
        for value, condition in reversed(pieces):
            text = f"ufl.conditional({self._print(condition)}, {self._print(value)}, {text})"
        return text


# PythonCodePrinter prints the functions it knows as math.*: route them all through
# _print_Function, which prints the UFL ones and rejects the rest by name.
for _name in {*_FUNCTIONS, *_known_functions, *_known_functions_math}:
    if f"_print_{_name}" not in vars(UFLPrinter):
        setattr(UFLPrinter, f"_print_{_name}", UFLPrinter._print_Function)
for _name in _known_constants_math:  # pi, E, ... as float literals, never math.pi
    setattr(UFLPrinter, f"_print_{_name}", UFLPrinter._print_Rational)


def _function(name: str, doc: str, exprs: list[sp.Expr], shape: tuple[int, ...],
              system: OdeSystem, printer: UFLPrinter) -> str:
    """def name(c, x, p): cse of the non-zero exprs, returned as a (nested) list."""
    nonzero = [k for k, e in enumerate(exprs) if e != 0]
    used, temporaries, codes = cse_code([exprs[k] for k in nonzero], printer, "UFL", "basic")
    body = (loads(system.states, used, "c_{k} = c[{k}]")
            + loads(system.inputs, used, "x_{k} = x[{k}]")
            + loads(system.params, used, "p_{k} = p[{k}]") + temporaries)
    flat = ["None"] * len(exprs)
    for k, code in zip(nonzero, codes):
        flat[k] = code
    if len(shape) == 1:
        result = "[" + ", ".join(flat) + "]"
    else:
        rows = [flat[i * shape[1]:(i + 1) * shape[1]] for i in range(shape[0])]
        result = "[" + ", ".join("[" + ", ".join(r) + "]" for r in rows) + "]"
    lines = [f"def {name}(c, x, p):", f'    """{doc}"""']
    lines += [f"    {b}" for b in body] + [f"    return {result}"]
    return "\n".join(lines)


def ufl_source(system: OdeSystem, d: Derivatives) -> str:
    """Text of the UFL module (see the module docstring) for ``system``."""
    printer = UFLPrinter(symbol_names(system, "x"))
    ns = len(system.states)
    header = f'"""UFL rates and Jacobian of network {system.name!r} (printed by netdsl)."""\n'
    rates = _function("rates", f"dc/dt: [{ns}] UFL expressions (1/year).", list(d.rates),
                      (ns,), system, printer)
    jacobian = _function("jacobian", f"d rates / d c: [{ns}][{ns}], None where zero.",
                         list(d.jacobian), (ns, ns), system, printer)
    return header + PREAMBLE + "\n\n" + rates + "\n\n\n" + jacobian + "\n"


def load_ufl(system: OdeSystem, d: Derivatives):
    """(rates, jacobian) functions of (c, x, p) of ``ufl_source``, imported through the code
    cache (``netdsl.codegen.cache``; needs ufl)."""
    module = cache.load_module(ufl_source(system, d), "netdsl_ufl")
    return module.rates, module.jacobian
