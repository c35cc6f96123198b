"""Everything an objective of a PEtab problem holds, built once per problem (one compile)."""

from __future__ import annotations

import copy
from dataclasses import dataclass

from netdsl.calibration.objective import Estimated
from netdsl.calibration.petab_mapping import (Values, carries_over, check_estimated_used,
                                              conditions, observables, overridden_species,
                                              simulations)
from netdsl.calibration.petab_model import Model
from netdsl.calibration.petab_priors import Priors
from netdsl.calibration.petab_simulation import Simulator
from netdsl.calibration.petab_problem import Problem, read_problem


@dataclass
class Built:
    problem: Problem
    observables: list
    conditions: list
    priors: Priors
    simulator: object
    estimated: Estimated


def build(path, *, rtol: float, atol: float) -> Built:
    """The problem at ``path`` read, checked, mapped and compiled."""
    problem = read_problem(path)
    values = Values(problem)
    table, sims, mappings = simulations(problem)
    solved, prescribed = overridden_species(problem)

    def mapped(init):
        model = Model(copy.deepcopy(problem.network), str(problem.model_file), init,
                      sorted(prescribed))
        obs = observables(problem, model)
        return model, obs, conditions(problem, model, values, obs, table, sims, mappings)
    model, obs, conds = mapped(sorted(solved))
    general = not carries_over(conds)
    if general:             # a petab_init_ parameter per species (see petab_objective)
        model, obs, conds = mapped(problem.network.solved_species)
    check_estimated_used(problem, values, conds)
    estimated = values.estimated(problem)
    priors = Priors(problem.petab.parameter_df, estimated.names, estimated.scales,
                    str(problem.yaml))
    simulator = Simulator(model, len(estimated.names), general, rtol, atol)
    return Built(problem, obs, conds, priors, simulator, estimated)
