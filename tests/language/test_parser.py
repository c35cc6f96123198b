"""Parsing `.net` text: structure, located syntax errors with hints, and semantic errors."""

import pytest
import sympy as sp

from netdsl.errors import ModelError, ModelWarning, NetSyntaxError
from netdsl.network.functions import Hill, Pos
from netdsl.language.expressions import parse_expression
from netdsl.language.parser import load_network, parse_network

A, B, C, k = sp.symbols("A B C k")


def system(text, **overrides):
    return parse_network(text, "m.net").to_ode_system(overrides or None)


def syntax_error(text):
    with pytest.raises(NetSyntaxError) as info:
        parse_network(text, "m.net")
    return info.value


@pytest.mark.parametrize("text, line, column, hint", [
    ("species A, B\nA -> B\n", 2, 7, "needs a rate"),
    ("species A, B\n\nA + B -> C\n", 3, 11, "needs a rate"),
    ("species A, B\nA & => B\n", 2, 5, "both sides"),
    ("species A, B\nA | | B => C\n", 2, 5, "both sides"),
    ("species A, B\n(A & B => C\n", 2, 8, "parentheses"),
    ("param k = (1 + 2\n", 1, 17, "parentheses"),
    ("species A\n-> A @ (k\n", 2, 10, "parentheses"),
    ("species A [D = 1\n", 1, 17, "brackets"),
    ("param k 1\n", 1, 9, "needs a value"),
    ("param k = 1 +\n", 1, 14, "incomplete"),
    ("species A,B,C\nA & B -> C @ k\n", 2, 7, "cannot be mixed"),
    ("species A\nA =>\n", 2, 5, "target"),
])
def test_syntax_errors_are_located_with_a_hint(text, line, column, hint):
    err = syntax_error(text)
    assert (err.file, err.line, err.column) == ("m.net", line, column)
    assert err.hint and hint in err.hint
    rendered = str(err)
    assert rendered.startswith(f"m.net:{line}:{column}: error:")
    assert err.source_line in rendered and "^" in rendered


def test_unexpected_character_is_named():
    err = syntax_error("species A\n-> A @ k$\n")
    assert (err.line, err.column) == (2, 9) and "'$'" in str(err)


def test_bionetgen_file_is_recognised():
    text = "# BNG output\nbegin parameters\n  1 k 1.0\nend parameters\n"
    with pytest.raises(ModelError, match="BioNetGen") as info:
        parse_network(text, "bng.net")
    assert info.value.line == 2


def test_comments_blank_lines_continuations_and_no_final_newline():
    net = parse_network("# c\n\nspecies A, \\\n  B  # trailing\nA -> B @ 2", "m.net")
    s = net.to_ode_system()
    assert s.rhs == (-2 * A, 2 * A)


def test_expression_syntax():
    X, Y = sp.symbols("X Y")
    assert parse_expression("-10/3*(abs(X)+abs(Y))^2") == \
        sp.Rational(-10, 3) * (sp.Abs(X) + sp.Abs(Y)) ** 2
    assert parse_expression("2**3 - -1") == 9
    assert parse_expression("-X^2") == -X**2
    assert parse_expression("1e-3 * .5") == sp.Float(5e-4)


@pytest.mark.parametrize("text, message, line", [
    ("species A\nA -> B @ 1\n", "unknown species 'B'", 2),
    ("species A\nspecies A\n", "duplicate name 'A'", 2),
    ("species A\nparam A = 1\n", "duplicate name 'A'", 2),
    ("species X\n", "reserved", 1),
    ("species A\nparam k = -1\nA -> @ k\n", "negative rate", 3),
    ("species A\n-> A @ -2\n", "negative rate", 2),
    ("species A\nA -> @ kk\n", "undeclared name 'kk'", 2),
    ("species A, B\nA => B [EC50 = 0]\n", "EC50 must be > 0", 2),
    ("species A, B\nA => B [n = 1, EC50 = 0.5]\n", "infinite or negative", 2),
    ("species A, B\nA => B [n = 2, EC50 = 0.8]\n", "infinite or negative", 2),
    ("species A, B\nA => B [q = 1]\n", "unknown option 'q'", 2),
    ("species A, B\n0 A -> B @ 1\n", "positive integer", 2),
    ("species A, B\n1.5 A -> B @ 1\n", "positive integer", 2),
    ("species A [foo = 1]\n", "unknown option 'foo'", 1),
    ("species A [D = -1]\nA -> @ 1\n", "must be >= 0", 1),
    ("species A, B\nA -> B @ 1, 2\n", "takes one rate", 2),
    ("species A, B\nA <-> B @ 1\n", "needs two rates", 2),
    ("species T [prescribed = 1], A\nA -> T @ 1\n", "cannot be a product", 2),
    ("species A\n-> A @ foo(1)\n", "unknown function 'foo'", 2),
    ("species A, B\nA -> B @ k*A\nparam k = 1\n", "reads species 'A'", 2),
    ("species A\nparam p = q\nparam q = p\n-> A @ p\n", "circular definition: p -> q -> p", 2),
    ("species A\nparam k = kk*2\n-> A @ k\n", "undeclared name 'kk' in the definition of 'k'", 2),
])
def test_semantic_errors_are_located(text, message, line):
    with pytest.raises(ModelError, match=message) as info:
        system(text)
    assert info.value.line == line and info.value.file == "m.net"


def test_a_loop_of_definitions_is_named_where_it_starts():
    text = "species A\nfield f = 2*c\nparam a = b + 1\nparam b = f*3\nparam c = a\n-> A @ a\n"
    with pytest.raises(ModelError) as info:
        system(text)
    assert info.value.message == "circular definition: f -> c -> a -> b -> f"
    assert (info.value.line, info.value.column) == (2, 7)
    assert system(text, c=1.0).rhs == (6 * sp.Symbol("c") + 1,)   # overriding c breaks it


@pytest.mark.parametrize("text, message, hint", [
    ("species pSmad, B\npSmd -> B @ 1\n", "unknown species 'pSmd' in reaction",
     "did you mean 'pSmad'? (or declare it: species pSmd)"),
    ("species pSmad, B\npSmd => B\n", "unknown species 'pSmd' in rule",
     "did you mean 'pSmad'?"),
    ("species A\nparam kdeg = 1\nA -> @ kdg\n", "undeclared name 'kdg' in rate",
     "did you mean 'kdeg'? (or declare it with 'param kdg = ...' or as a species)"),
    ("species A\nparam kdeg = 1\nparam k = 2*kdg\nA -> @ k\n",
     "undeclared name 'kdg' in the definition of 'k'", "did you mean 'kdeg'?"),
    ("species A\nA -> @ 1\nzzz -> A @ 1\n", "unknown species 'zzz' in reaction",
     "declare it: species zzz"),
])
def test_unknown_names_suggest_the_nearest_known_one(text, message, hint):
    with pytest.raises(ModelError) as info:
        system(text)
    assert info.value.message == message and info.value.hint.startswith(hint), info.value.hint


@pytest.mark.parametrize("override, message, hint", [
    ({"Dm": -1e-3}, "diffusivity D of 'A' must be >= 0 (got -0.001); Dm = -0.001 comes from "
                    "--set / the scene's [parameters] (params= in Python)",
     "the model's own definition: Dm = 0"),
    ({"kd": -2}, "negative rate constant (kd = -2); kd = -2 comes from --set", "the model's "
                 "own definition: kd = 0.5; rate constants must be >= 0"),
    ({"e": 1.5}, "EC50 must be < 1 for the normalized Hill function (got EC50 = 1.5); e = 1.5 "
                 "comes from --set", "the model's own definition: e = 0.4"),
])
def test_an_overridden_value_is_blamed_on_the_override(override, message, hint):
    text = "species A [D = Dm], B\nparam Dm = 0\nparam kd = 0.5\nparam e = 0.4\n" \
           "A -> @ kd\nA => B [EC50 = e]\n"
    with pytest.raises(ModelError) as info:
        system(text, **override)
    assert info.value.message.startswith(message) and info.value.hint.startswith(hint), \
        str(info.value)


def test_a_bad_value_in_the_file_is_not_blamed_on_an_override():
    with pytest.raises(ModelError) as info:
        system("species A [D = Dm]\nparam Dm = -1\nparam k = 1\nA -> @ k\n", k=2.0)
    assert info.value.message == "diffusivity D of 'A' must be >= 0 (got -1)"
    assert info.value.line == 1 and info.value.hint is None


def test_species_never_produced_or_consumed_warns():
    with pytest.warns(ModelWarning, match="'B' is never produced or consumed"):
        system("species A, B\nA -> @ 1\n")


def test_unknown_override_is_an_error():
    with pytest.raises(ModelError, match="no parameter named 'nope'"):
        system("species A\nA -> @ 1\n", nope=1)


def test_a_misspelt_override_suggests_the_name():
    net = parse_network("species A, T [prescribed = 1]\nparam kdeg = 1\nA -> @ kdeg\n", "m.net")
    for call in (lambda: net.to_ode_system({"kdg": 1.0}),
                 lambda: net.split_assignments({"kdg": "1"})):
        with pytest.raises(ModelError) as info:
            call()
        assert info.value.hint.startswith("did you mean 'kdeg'? "), info.value.hint
    with pytest.raises(ModelError) as info:
        net.split_assignments({"TT": "1"})
    assert info.value.hint.startswith("did you mean 'T'? parameters: kdeg; inputs: T, X")


def test_mass_action_convention_is_plain_k_a_squared():
    s = system("species A, B\nparam k = 3\n2 A -> B @ k\n")
    assert sp.simplify(s.rhs[0] - (-2 * k * A**2)) == 0
    assert sp.simplify(s.rhs[1] - k * A**2) == 0
    s = system("species A, B\nparam k = 3\n2 A -> B @ k [combinatoric = 1]\n")
    assert sp.simplify(s.rhs[1] - k * A**2 / 2) == 0


def test_reversible_supply_and_sink():
    s = system("species A, B, C\nparam kf = 1\nparam kr = 2\nA + B <-> C @ kf, kr\n"
               "-> A @ 0.5\nC -> @ 3\n")
    kf, kr = sp.symbols("kf kr")
    net = kf * A * B - kr * C
    assert sp.simplify(s.rhs[0] - (-net + 0.5)) == 0
    assert sp.simplify(s.rhs[2] - (net - 3 * C)) == 0


def test_logic_rules_combine_by_or_and_scale_by_kh():
    s = system("defaults n = 1.2, EC50 = 0.5\nspecies A, B, C [kH = 2], D\n"
               "A & !B => C [w = 0.8]\n=> C [w = 0.3]\n(A | D) => B\nC -> @ 1\n")
    fa, fb, fd = (Hill(x, sp.Float(1.2), sp.Float(0.5)) for x in (A, B, sp.Symbol("D")))
    r1 = 0.8 * fa * Pos(1 - fb)
    expected = 2 * (r1 + 0.3 - r1 * 0.3) - C
    assert sp.simplify(s.rhs[2] - expected) == 0
    assert sp.simplify(s.rhs[1] - (fa + fd - fa * fd)) == 0


def test_coupling_is_detected_and_folded_when_inactive():
    text = ("species A\nparam a_amp = 0\nparam s = 1 + a_amp*tr_sigma\n-> A @ s\nA -> @ 1\n")
    assert not system(text).two_way
    two_way = system(text, a_amp=2)
    assert two_way.two_way and [m.name for m in two_way.mechanical_inputs] == ["tr_sigma"]


def test_paper_models_load():
    for name in ("graft", "aneurysm"):
        net = load_network(f"models/{name}.net")
        assert not net.to_ode_system().two_way
        assert net.to_ode_system({"a_amp": 1}).two_way
    aneurysm = load_network("models/aneurysm.net").to_ode_system()
    assert [s.name for s in aneurysm.states] == ["MAPK", "Smad", "MMP", "TIMP"]
    assert aneurysm.diffusivity == (0, 0, 0, 0)
    assert [s.name for s in aneurysm.inputs] == ["TGFb", "Z"]


def test_missing_file_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        load_network(tmp_path / "nope.net")


@pytest.mark.parametrize("text", ["", "# only a comment\n\n", "param k = 1\n"])
def test_a_network_without_species_is_a_model_error(text):
    with pytest.raises(ModelError, match="no species declared") as info:
        system(text)
    assert str(info.value).startswith("m.net: error: no species declared")


def test_a_network_of_prescribed_species_only_compiles_to_an_empty_system(tmp_path):
    import numpy as np

    from netdsl.codegen import compile_system

    with pytest.warns(ModelWarning):
        s = system("param c = 2\nspecies A [prescribed = c]\n")
    assert s.states == () and s.rhs == ()
    cs = compile_system(s, tmp_path)
    assert cs.ns == 0 and cs.nnz == 0
    assert cs.rates(np.zeros((1, 0)), np.zeros((1, 1))).shape == (1, 0)
    assert cs.prescribe(np.zeros((1, 1)))[0, 0] == 2.0
