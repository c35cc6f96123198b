"""A PEtab v1 problem as an objective (``load_objective``) and evaluated at its nominal
parameters (``simulate_problem``, ``netdsl simulate PROBLEM.yaml``).

The pieces, in the order data flows: ``petab_problem`` (read and check the YAML, the model
and the tables), ``petab_model`` (the compiled network, initial values, observable
formulae), ``petab_mapping`` (tables to arrays per simulation condition), ``petab_priors``,
``petab_objective`` (value, gradient, Fisher information) and ``petab_simulate``.
"""

from __future__ import annotations

from netdsl.calibration.petab_objective import PetabObjective
from netdsl.calibration.petab_simulate import simulate_problem

__all__ = ["load_objective", "simulate_problem"]


def load_objective(path, *, rtol: float = 1e-8, atol: float = 1e-10) -> PetabObjective:
    """The objective (negative log-posterior, exact gradient) of the PEtab problem whose YAML
    file is ``path``; rtol and atol are the integrators' tolerances."""
    return PetabObjective(path, rtol=rtol, atol=atol)
