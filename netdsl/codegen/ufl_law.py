"""Print a strain energy (or any scalar sympy expression of named operands) as UFL.

``energy_source(W, invariants, params)`` is the text of a small Python module, loaded through
the code cache (`netdsl.codegen.cache`) by ``energy_function``, with one function

    energy(<invariants...>, p) -> UFL expression of W

whose arguments are the invariants named by `invariants` in that order (the backend passes
`netdsl.mechanics.laws.INVARIANTS`: I1, I2, J, I4, I5, I6, I7, I8 and the isochoric I1bar, ...,
as UFL expressions of its Fe and fibre vectors) and p, the parameter values in `params` order.
The DOLFINx backend differentiates the result with ``ufl.diff`` (stress) and ``ufl.derivative``
(tangent): the law is written once, in the scene or in `netdsl.mechanics.laws`, never again by
hand. ``ufl_expression(expr, operands)`` evaluates a printed expression directly for small
fields (direction vectors of X, Y, Z). The printer is the chemistry's
(`netdsl.codegen.ufl_printer.UFLPrinter`: ufl math, conditionals for Step/Pos).
"""

from __future__ import annotations

import sympy as sp

from netdsl.codegen import cache
from netdsl.codegen.printing import print_or_fail
from netdsl.codegen.ufl_printer import PREAMBLE, UFLPrinter


def energy_source(W: sp.Expr, invariants: tuple[str, ...], params: tuple[str, ...]) -> str:
    """Text of the module defining ``energy(*invariants, p)`` (see module doc)."""
    names = {s: s.name for s in W.free_symbols if s.name in invariants}
    names.update({s: f"p_{s.name}" for s in W.free_symbols if s.name in params})
    printer = UFLPrinter(names)
    body = [f"p_{n} = p[{k}]" for k, n in enumerate(params)]
    body.append(f"return {print_or_fail(printer, W, 'UFL')}")
    lines = [f"def energy({', '.join(invariants)}, p):",
             f'    """W = {W} (printed by netdsl)."""'] + [f"    {b}" for b in body]
    return '"""UFL strain energy (printed by netdsl)."""\n' + PREAMBLE + "\n\n" + \
        "\n".join(lines) + "\n"


def energy_function(W: sp.Expr, invariants: tuple[str, ...], params: tuple[str, ...]):
    """The ``energy`` function of ``energy_source`` imported through the code cache."""
    source = energy_source(W, tuple(invariants), tuple(params))
    return cache.load_module(source, "netdsl_ufl_law").energy


def ufl_expression(expr: sp.Expr, operands: dict):
    """The UFL value of a sympy expression whose symbols are keys of ``operands`` (UFL
    operands or numbers)."""
    import ufl
    names = {s: f"_v{k}" for k, s in enumerate(operands)}
    printer = UFLPrinter(names)
    namespace: dict = {"ufl": ufl}
    exec(PREAMBLE, namespace)                      # Pos, Step, Hill helpers  # noqa: S102
    namespace.update({names[s]: v for s, v in operands.items()})
    return eval(print_or_fail(printer, sp.sympify(expr), "UFL"), namespace)  # noqa: S307
