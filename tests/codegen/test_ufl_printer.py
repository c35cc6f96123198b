"""The UFL printer's text (no UFL needed): functions, conditionals, zeros, unsupported nodes.
Numerical agreement with the numba kernels is tested in tests/backends/dolfinx."""

import pytest
import sympy as sp

from netdsl.cli import main
from netdsl.codegen.derive import derive
from netdsl.codegen.ufl_printer import UFLPrinter, ufl_source
from netdsl.errors import NetdslError
from netdsl.network.functions import Hill, Pos, Step
from netdsl.network.odesystem import OdeSystem

a, b, x, k = sp.symbols("a b x k")
NAMES = {a: "c_0", b: "c_1", x: "x_0", k: "p_0"}


def text(expr):
    return UFLPrinter(NAMES).doprint(expr)


def test_functions_and_numbers_print_as_ufl():
    assert text(sp.exp(x) + sp.log(x)) in ("ufl.exp(x_0) + ufl.ln(x_0)",
                                           "ufl.ln(x_0) + ufl.exp(x_0)")
    assert text(sp.Abs(x)) == "abs(x_0)"
    assert text(sp.sqrt(x)) == "ufl.sqrt(x_0)"
    assert text(sp.Rational(1, 4) * x).replace("(0.25)", "0.25") == "0.25*x_0"
    assert text(sp.pi * x) == f"{float(sp.pi)!r}*x_0"
    assert text(x**-2) == "1.0/(x_0**2)" and text(x**k) == "x_0**(p_0)"
    assert text(sp.Max(x, a, 0.5)).count("ufl.max_value(") == 2
    assert text(Hill(a, 2, 0.5) * Pos(1 - a) + Step(x)).count("Hill(c_0, 2.0, 0.5)") == 1


def test_piecewise_and_relations_become_nested_conditionals():
    pw = sp.Piecewise((a, x > 1), (b, sp.And(a <= 1, x > 0)), (0, True))
    assert text(pw) == ("ufl.conditional(ufl.gt(x_0, 1.0), c_0, ufl.conditional("
                        "ufl.And(ufl.le(c_0, 1.0), ufl.gt(x_0, 0.0)), c_1, 0.0))")
    with pytest.raises(NetdslError, match="otherwise"):
        text(sp.Piecewise((a, x > 1)))


def test_a_function_without_a_ufl_form_is_named():
    with pytest.raises(NetdslError, match="gamma"):
        text(sp.gamma(x))


def test_module_has_rates_and_a_jacobian_with_structural_zeros():
    system = OdeSystem(states=(a, b), inputs=(x,), params=(k,), param_values=(2.0,),
                       rhs=(k * Hill(x, 2, 0.5) - a, -b), name="two")
    source = ufl_source(system, derive(system))
    assert "import math" not in source and "math." not in source
    assert "def rates(c, x, p):" in source and "def jacobian(c, x, p):" in source
    assert "return [[-1.0, None], [None, -1.0]]" in source
    compile(source, "<ufl>", "exec")


def test_compile_emits_the_ufl_module(tmp_path, capsys):
    target = tmp_path / "aneurysm_ufl.py"
    assert main(["compile", "models/aneurysm.net", "--emit", "ufl", str(target)]) == 0
    source = target.read_text()
    assert "import ufl" in source and "HillDc(" in source and "ufl.conditional" in source
    assert main(["compile", "models/aneurysm.net", "--emit", "c", str(target)]) == 2
    assert "expected py" in capsys.readouterr().err


def test_parameters_are_operands_not_numbers_in_the_ufl_text(systems):
    """DOLFINx reads p from a vector Constant: the forms do not change with a value."""
    first, second = systems["aneurysm"](n=1.3), systems["aneurysm"](n=1.7, ec50=0.6)
    source = ufl_source(first, derive(first))
    assert source == ufl_source(second, derive(second))
    assert "p_0 = p[0]" in source and "1.3" not in source
