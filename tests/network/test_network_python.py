"""Building a Network from Python gives the same system as the text form."""

import sympy as sp

from netdsl.network.model import Network
from netdsl.language.parser import parse_network


def test_python_built_network_equals_parsed_one():
    net = Network("toy")
    net.add_species("A", init=1)
    net.add_species("B")
    net.add_parameter("k", 2)
    net.add_reaction({"A": 1}, {"B": 1}, "k")
    net.add_reaction({"B": 1}, {}, 0.5)
    text = parse_network("species A [init = 1], B\nparam k = 2\nA -> B @ k\nB -> @ 0.5\n")
    a, b = net.to_ode_system(), text.to_ode_system()
    assert all(sp.simplify(x - y) == 0 for x, y in zip(a.rhs, b.rhs))
    assert a.initial == b.initial == (1.0, 0.0)
