"""The symbolic ODE system a network converts to: the one source every printer reads.

    dc/dt = rhs(c, x, p)

- ``states``  (ns symbols): solved species, in the column order of ``c[N, ns]``.
- ``inputs``  (nf symbols): per-point values the caller supplies, in the column order of
  ``fields[N, nf]``: prescribed species, reference coordinates X, Y, Z (mm), time t (year) and
  the mechanical inputs (tr_sigma in MPa, J, theta) that the network actually uses.
- ``params``  (np symbols): scalar parameters, passed as ``p[np]`` so that overrides need no
  recompilation; ``param_values`` holds their defaults (same order).
- ``rhs``     (ns expressions): the rate of change of each state (concentration / year).
- ``prescribed``: symbolic definition of each prescribed species (an input) in terms of the
  other inputs and params; the driver evaluates it to fill that input's column.
- ``mechanical_inputs``: the subset of inputs that come from the mechanics (tr_sigma, J, theta).
  Non-empty means the network is two-way coupled.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import sympy as sp

from netdsl.errors import NetdslError

COORDINATES = ("X", "Y", "Z")
TIME = "t"
MECHANICAL = ("tr_sigma", "J", "theta")
RESERVED = COORDINATES + (TIME,) + MECHANICAL


@dataclass(frozen=True)
class OdeSystem:
    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    params: tuple[sp.Symbol, ...]
    param_values: tuple[float, ...]
    rhs: tuple[sp.Expr, ...]
    prescribed: dict[sp.Symbol, sp.Expr] = field(default_factory=dict)
    diffusivity: tuple[float, ...] = ()   # D per state (mm^2/year); empty means all 0
    initial: tuple[float, ...] = ()       # initial value per state; empty means all 0
    name: str = "network"

    @property
    def mechanical_inputs(self) -> tuple[sp.Symbol, ...]:
        return tuple(s for s in self.inputs if s.name in MECHANICAL)

    @property
    def two_way(self) -> bool:
        """True when any rate (or prescribed input) reads a mechanical quantity."""
        return bool(self.mechanical_inputs)

    def with_fixed_inputs(self, names) -> "OdeSystem":
        """The system with the named prescribed species held at given values (not evaluated)."""
        names = set(names)
        return replace(self, prescribed={s: e for s, e in self.prescribed.items()
                                         if s.name not in names})

    def resolved_prescribed(self) -> dict[sp.Symbol, sp.Expr]:
        """Prescribed inputs rewritten in terms of non-prescribed inputs and params only."""
        pending = dict(self.prescribed)
        for _ in range(len(pending) + 1):
            nested = {s: e.xreplace(pending) for s, e in pending.items()}
            if nested == pending:
                return pending
            pending = nested
        cyclic = sorted(s.name for s, e in pending.items() if e.free_symbols & set(pending))
        raise NetdslError(f"prescribed inputs depend on each other in a cycle: {', '.join(cyclic)}")

    def with_local_response(self, species: str, names: tuple[str, ...]) -> "OdeSystem":
        """The system in which each named input m responds at each point to the state
        ``species`` (c_s): m -> m + m'·(c_s − c_s'), in every rate and through the prescribed
        inputs the rates read. The slopes m' (one column per name, in order) and the
        reference value c_s' (one column) are appended to the inputs; with m' = 0 the rates
        are those of this system. The two-way TR-BDF2 step uses it to treat the response of
        the stress to local growth implicitly (docs/theory.md §8.5)."""
        state = next(s for s in self.states if s.name == species)
        inputs = {s.name: s for s in self.inputs}
        slopes = tuple(sp.Symbol(f"{m}'") for m in names)
        reference = sp.Symbol(f"{species}'")
        response = {inputs[m]: inputs[m] + d * (state - reference)
                    for m, d in zip(names, slopes)}
        reads = {q: e for q, e in self.resolved_prescribed().items()
                 if e.free_symbols & set(response)}
        rhs = tuple(e.xreplace(reads).xreplace(response) for e in self.rhs)
        return replace(self, inputs=self.inputs + slopes + (reference,), rhs=rhs)

    def input_row(self, values: dict[str, float]) -> np.ndarray:
        """One row [nf] of input columns: given values, else X = Y = Z = t = 0, J = theta = 1."""
        neutral = {"J": 1.0, "theta": 1.0}
        return np.array([values.get(s.name, neutral.get(s.name, 0.0)) for s in self.inputs],
                        dtype=np.float64)
