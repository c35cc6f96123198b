"""A PEtab v1 problem as an objective (``load_objective``) and evaluated at its nominal
parameters (``simulate_problem``, ``netdsl simulate PROBLEM.yaml``).

Supported: one SBML model (through netdsl's importer) or a netdsl ``.net`` file named in
``sbml_files``; conditions setting parameters, compartments and species (numbers or
parameter ids; NaN keeps the model's value), pre-equilibration, measurements at time inf
(steady state), observable and noise formulae with per-row observable and noise
parameters, normal and laplace noise on lin, log and log10, the parameter scales and every
``objectivePriorType``. Refused (a ``ModelError`` naming the file, and the row of a table):
what the SBML importer refuses (events, ...), other model languages, several models, mapping
tables, extensions, and the table errors of ``petab_problem``.

The pieces, in the order data flows: ``petab_problem`` (read and check the YAML, the model
and the tables), ``petab_model`` (the compiled network, initial values, observable
formulae), ``petab_mapping`` (tables to arrays per simulation condition), ``petab_priors``,
``petab_objective`` (value, gradient, Fisher information) and ``petab_simulate``.
"""

from __future__ import annotations

from netdsl.calibration.petab_objective import PetabObjective
from netdsl.calibration.petab_simulate import simulate_problem
from netdsl.errors import NetdslError

__all__ = ["load_objective", "simulate_problem"]


def load_objective(path, *, rtol: float = 1e-8, atol: float = 1e-10) -> PetabObjective:
    """The objective (negative log-posterior, exact gradient) of the PEtab problem whose YAML
    file is ``path``; rtol and atol are the integrators' tolerances (a NetdslError unless
    0 < rtol < 1 and atol > 0)."""
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(value, (int, float)) and 0 < value < 1):
            raise NetdslError(f"--{name} {value}: must be a number between 0 and 1 (the "
                              "integrators' relative and absolute tolerances, e.g. 1e-10)")
    return PetabObjective(path, rtol=rtol, atol=atol)
