"""The model side of a PEtab problem: the network compiled once (parameters, including the
per-condition ones, are run-time arguments), the initial values as functions of the
parameters, and the observable and noise formulae with their partial derivatives.

Condition-table overrides need two kinds of extra parameters, added to the network before
it is compiled (they change no rate): ``petab_init_<species>`` holds a solved species'
initial value where a condition sets it from a parameter (and carries the columns of
initial sensitivities, see ``petab_objective``), and ``petab_input_<species>`` is the value
of a prescribed (boundary or constant) species that a condition overrides.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import sympy as sp

from netdsl.errors import ModelError
from netdsl.network.model import Network

TIME = sp.Symbol("t")


def _fresh(network: Network, wanted: str) -> str:
    name, i = wanted, 2
    while name in network.locations:
        name, i = f"{wanted}_{i}", i + 1
    return name


def _definitions(network: Network) -> dict[sp.Symbol, sp.Expr]:
    """Derived parameters and fields (symbol -> definition)."""
    out = {sp.Symbol(k): v for k, v in network.params.items() if not v.is_Number}
    out.update({sp.Symbol(k): v for k, v in network.fields.items()})
    return out


def _resolve(expr: sp.Expr, subs: dict) -> sp.Expr:
    for _ in range(len(subs) + 2):
        new = expr.xreplace(subs)
        if new == expr:
            return new
        expr = new
    return expr


class Model:
    """The compiled network of a problem.

    init_species: solved species that get a ``petab_init_`` parameter; input_species:
    prescribed species that get a ``petab_input_`` parameter (their value in conditions
    that do not override it is the species' own prescribed value, which must be a number
    or a parameter)."""

    def __init__(self, network: Network, file: str, init_species=(), input_species=()):
        self.file = file
        self.input_default: dict[str, sp.Expr] = {}
        self.input_param: dict[str, str] = {}
        self.init_param: dict[str, str] = {}
        for name in input_species:
            self.input_default[name] = self._input_parameter(network, name)
        for name in init_species:
            self.init_param[name] = _fresh(network, f"petab_init_{name}")
            network.add_parameter(self.init_param[name], 1.0)   # read by no rate
        self.network = network
        self.system = network.to_ode_system()
        self.states = [s.name for s in self.system.states]
        self.params = [s.name for s in self.system.params]
        self._initial = Formula(self._initial_values(), self.system.states,
                                self.system.params)

    @functools.cached_property
    def compiled(self):
        """The compiled system (compiled on first use, so a Model only mapped costs none)."""
        from netdsl.codegen import compile_system
        return compile_system(self.system)

    def _input_parameter(self, network: Network, name: str) -> sp.Expr:
        species = network.species[name]
        default = _resolve(species.prescribed, _definitions(network))
        if not (default.is_Number or default.is_Symbol and default.name in network.params):
            raise ModelError(f"species '{name}' is overridden in the condition table, but its "
                             f"own value {default} is neither a number nor a parameter",
                             file=self.file)
        param = _fresh(network, f"petab_input_{name}")
        value = float(default) if default.is_Number else float(network.params[default.name])
        network.add_parameter(param, value)
        species.prescribed = sp.Symbol(param)
        self.input_param[name] = param
        return default

    def _initial_values(self) -> list[sp.Expr]:
        subs = _definitions(self.network)
        subs[TIME] = sp.Integer(0)
        return [_resolve(self.network.species[s].init, subs) for s in self.states]

    def param_index(self, name: str) -> int:
        return self.params.index(name)

    def state_index(self, name: str) -> int:
        return self.states.index(name)

    def initial(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(c0 [ns], d c0 / d p [ns, np]) of the model's own initial values at p [np]."""
        values, partials = self._initial.evaluate(np.zeros((1, 0)), p.reshape(1, -1),
                                                  np.zeros(1), np.zeros((1, 0)))
        G = np.zeros((len(self.states), len(self.params)))
        for (kind, j), d in partials.items():
            G[:, j] = d[:, 0]
        return values[:, 0], G

    def formula(self, exprs, q_symbols) -> "Formula":
        """A Formula of exprs in the model's states, parameters, time and q_symbols."""
        return Formula(exprs, self.system.states, self.system.params, tuple(q_symbols))

    def symbols(self) -> dict[str, sp.Expr]:
        """netdsl name -> its expression in states, parameters and time (derived parameters
        and prescribed species resolved)."""
        subs = _definitions(self.network)
        subs.update(self.system.resolved_prescribed())
        names = list(self.network.params) + list(self.network.species)
        return {n: _resolve(sp.Symbol(n), subs) for n in names}


@dataclass
class Formula:
    """Expressions [k] of states c, parameters p, time t and extra symbols q, printed once
    (numpy, common subexpressions shared) with their partial derivatives."""

    exprs: list
    states: tuple
    params: tuple
    q: tuple = ()

    def __post_init__(self):
        exprs = [sp.sympify(e) for e in self.exprs]
        used = set().union(*(e.free_symbols for e in exprs)) if exprs else set()
        slots = [("c", i, s) for i, s in enumerate(self.states) if s in used]
        slots += [("p", i, s) for i, s in enumerate(self.params) if s in used]
        slots += [("q", i, s) for i, s in enumerate(self.q) if s in used]
        self.keys = [(kind, i) for kind, i, _ in slots]
        args = [s for _, _, s in slots] + [TIME]
        outputs = exprs + [sp.diff(e, s) for _, _, s in slots for e in exprs]
        self._f = sp.lambdify(args, outputs, "numpy", cse=True)
        self._k = len(exprs)

    def evaluate(self, c, p, t, q) -> tuple[np.ndarray, dict]:
        """Values [k, n] and partials {(kind, index): [k, n]} at n points: c [n, ns],
        p [n, np], t [n], q [n, nq] (kind "c", "p" or "q")."""
        n = len(t)
        source = {"c": c, "p": p, "q": q}
        out = self._f(*[source[kind][:, i] for kind, i in self.keys], t)
        out = [np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)) for v in out]
        k = self._k
        values = np.array(out[:k]).reshape(k, n)
        partials = {key: np.array(out[k + j * k:k + (j + 1) * k]).reshape(k, n)
                    for j, key in enumerate(self.keys)}
        return values, partials
