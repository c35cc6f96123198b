"""From the PEtab tables to arrays: for every simulation condition the model parameters
(``petab.v1.get_optimization_to_simulation_parameter_mapping``), the species and
compartment overrides of the condition table, and the measurements grouped by observable
with their observable and noise parameters row by row.

A value is either a constant or the linear value of an estimated parameter: ``Sourced``
holds an array of them (constant where ``index`` is -1, else x_lin[index]).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from netdsl.calibration.objective import Estimated
from netdsl.calibration.petab_model import TIME, Model
from netdsl.calibration.petab_problem import (Problem, is_missing, number, observable_kind,
                                             quiet)
from netdsl.calibration.scales import to_scale
from netdsl.errors import ModelError


@dataclass
class Sourced:
    """Values [...]: const where index < 0, else the estimated parameter x_lin[index]."""

    const: np.ndarray
    index: np.ndarray

    def values(self, x_lin: np.ndarray) -> np.ndarray:
        out = self.const.copy()
        mask = self.index >= 0
        out[mask] = x_lin[self.index[mask]]
        return out

    def matrix(self, nx: int) -> np.ndarray:
        """d values / d x_lin [n, nx] of a 1-d Sourced."""
        R = np.zeros((self.index.size, nx))
        rows = np.nonzero(self.index >= 0)[0]
        R[rows, self.index[rows]] = 1.0
        return R


class Values:
    """Resolves table entries (numbers or parameter ids) to (constant, estimated index)."""

    def __init__(self, problem: Problem):
        df = problem.petab.parameter_df
        self.ids = list(problem.petab.x_free_ids)
        self.index = {pid: k for k, pid in enumerate(self.ids)}
        self.nominal = {pid: float(v) for pid, v in df["nominalValue"].items()
                        if not is_missing(v)}
        self.file = str(problem.yaml)

    def source(self, value, where: str) -> tuple[float, int]:
        if isinstance(value, str) and number(value) is not None:
            value = float(value)
        if not isinstance(value, str):
            return float(value), -1
        if value in self.index:
            return np.nan, self.index[value]
        if value in self.nominal:
            return self.nominal[value], -1
        raise ModelError(f"{where}: '{value}' is neither a number nor a parameter of the "
                         "parameter table", file=self.file)

    def estimated(self, problem: Problem) -> Estimated:
        df = problem.petab.parameter_df.loc[self.ids]
        scales = tuple(df["parameterScale"])
        return Estimated(tuple(self.ids), scales,
                         to_scale(df["lowerBound"].astype(float), scales),
                         to_scale(df["upperBound"].astype(float), scales),
                         to_scale(df["nominalValue"].astype(float), scales))


@dataclass
class Block:
    """The measurements of one observable in one condition: their rows in the measurement
    table [n], times [n] (inf: steady state), values [n] and the observable's q symbols
    row by row (Sourced [n, nq])."""

    observable: int
    rows: np.ndarray
    times: np.ndarray
    measurements: np.ndarray
    q: Sourced


@dataclass
class Condition:
    """One simulation: the simulation condition (and pre-equilibration condition, "" for
    none), the model parameters of each (Sourced [np]), the initial values each sets
    (state index -> (const, index); NaN entries are left out) and the measurement blocks."""

    sim: str
    preeq: str
    p_sim: Sourced
    p_pre: Sourced | None
    init_sim: dict[int, tuple[float, int]]
    init_pre: dict[int, tuple[float, int]]
    blocks: list[Block] = field(default_factory=list)


@dataclass
class Observable:
    """An observable: its id, formula [h, sigma] (a petab_model.Formula), q symbol ids,
    transformation and noise distribution."""

    id: str
    formula: object
    q: tuple[str, ...]
    transformation: str
    distribution: str


def overridden_species(problem: Problem) -> tuple[set[str], set[str]]:
    """(solved species set from a parameter id in some condition, prescribed species set in
    some condition), netdsl names."""
    network = problem.network
    solved, prescribed = set(), set()
    for column in problem.petab.condition_df.columns:
        name = problem.name(column)
        species = network.species.get(name)
        if species is None:
            continue
        values = problem.petab.condition_df[column]
        if species.prescribed is not None:
            if any(not is_missing(v) for v in values):
                prescribed.add(name)
        elif any(isinstance(v, str) and not is_missing(v) and number(v) is None
                 for v in values):
            solved.add(name)
    return solved, prescribed


def _model_parameters(problem: Problem, model: Model, values: Values, mapping: dict,
                      condition: str) -> Sourced:
    """The model parameters [np] of one condition: petab's mapping dict, then the condition
    table's compartment columns and the species that have a parameter of their own."""
    const = np.array(model.system.param_values, dtype=np.float64)
    index = np.full(const.size, -1, dtype=np.int64)
    params = {n: j for j, n in enumerate(model.params)}
    for pid, value in mapping.items():
        j = params.get(problem.name(pid))
        if j is None or (isinstance(value, float) and np.isnan(value)):
            continue
        const[j], index[j] = values.source(value, f"parameter '{pid}' in condition "
                                                  f"'{condition}'")
    for name, default in model.input_default.items():      # the species' own value
        if default.is_Symbol:
            j, k = params[model.input_param[name]], params[default.name]
            const[j], index[j] = const[k], index[k]
    df = problem.petab.condition_df
    own = dict(model.input_param, **model.init_param)
    sbml_params = set(problem.petab.model.get_parameter_ids())
    for column in df.columns:
        name = problem.name(column)
        target = own.get(name, name if name in params and column not in sbml_params
                         else None)
        entry = df.loc[condition, column]
        if name in model.network.params and name not in params and not is_missing(entry):
            raise ModelError(f"column '{column}' of the condition table: '{column}' is defined "
                             "by an expression in the model (an assignment), so a condition "
                             "cannot set it", file=str(problem.yaml))
        if target is None or is_missing(entry) or name in model.network.species and \
                name not in own:
            continue
        const[params[target]], index[params[target]] = values.source(
            entry, f"column '{column}' of condition '{condition}'")
    return Sourced(const, index)


def _initial_overrides(problem: Problem, model: Model, values: Values,
                       condition: str) -> dict[int, tuple[float, int]]:
    """state index -> (const, index) of the solved species the condition sets (not NaN)."""
    df = problem.petab.condition_df
    out = {}
    for column in df.columns:
        name = problem.name(column)
        if name not in model.states or is_missing(df.loc[condition, column]):
            continue
        out[model.state_index(name)] = values.source(
            df.loc[condition, column], f"column '{column}' of condition '{condition}'")
    return out


PLACEHOLDER = re.compile(r"^(observable|noise)Parameter([0-9]+)_(.+)$")


def observables(problem: Problem, model: Model) -> list[Observable]:
    """The observables of the problem in the order of the observable table."""
    from petab.v1.math import sympify_petab
    symbols = model.symbols()
    out = []
    for obs, row in problem.petab.observable_df.iterrows():
        exprs = [sympify_petab(row["observableFormula"]), sympify_petab(row["noiseFormula"])]
        subs, q = {}, []
        for s in sorted(set().union(*(e.free_symbols for e in exprs)), key=str):
            name = problem.name(s.name)
            if s.name == "time":
                subs[s] = TIME
            elif name in symbols and not PLACEHOLDER.match(s.name):
                subs[s] = symbols[name]
            else:
                subs[s] = sp.Symbol(f"petab_q_{len(q)}")
                q.append(s.name)
        exprs = [e.xreplace(subs) for e in exprs]
        known = set(model.system.states) | set(model.system.params) | {TIME} | \
            {subs[s] for s in subs if s.name in q}
        strange = sorted(str(s) for e in exprs for s in e.free_symbols - known)
        if strange:
            raise ModelError(f"observable '{obs}' reads {', '.join(strange)}, which a "
                             "well-mixed simulation does not give", file=str(problem.yaml))
        formula = model.formula(exprs, [sp.Symbol(f"petab_q_{k}") for k in range(len(q))])
        out.append(Observable(obs, formula, tuple(q), *observable_kind(row)))
    return out


def where(problem: Problem, position: int) -> tuple[str, int | None]:
    """(file, line) of measurement row ``position`` (line None with several files)."""
    if len(problem.measurement_files) == 1:
        return str(problem.measurement_files[0]), position + 2
    return str(problem.yaml), None


def _row_q(problem: Problem, values: Values, observable: Observable, row, position: int,
           mapping: dict) -> list[tuple[float, int]]:
    """(const, index) of each q symbol of the observable in one measurement row."""
    from petab.v1 import split_parameter_replacement_list
    lists = {kind: split_parameter_replacement_list(row.get(f"{kind}Parameters", np.nan))
             for kind in ("observable", "noise")}
    out = []
    for qid in observable.q:
        m = PLACEHOLDER.match(qid)
        where = f"observable '{observable.id}'"
        if m and m.group(3) == observable.id:
            given = lists[m.group(1)]
            n = int(m.group(2))
            if n > len(given):
                file, line = where(problem, position)
                raise ModelError(f"{m.group(1)}Parameters gives {len(given)} value(s), but "
                                 f"observable '{observable.id}' reads {qid}", file=file,
                                 line=line)
            out.append(values.source(given[n - 1], where))
        elif qid in mapping and not (isinstance(mapping[qid], float)
                                     and np.isnan(mapping[qid])):
            out.append(values.source(mapping[qid], where))
        else:
            out.append(values.source(qid, where))
    return out


def _blocks(problem: Problem, values: Values, obs: list[Observable], rows, mapping: dict
            ) -> list[Block]:
    """The measurement blocks of one condition (rows: the condition's part of the table)."""
    index = {o.id: k for k, o in enumerate(obs)}
    blocks = []
    for obs_id, part in rows.groupby("observableId", sort=False):
        o = obs[index[obs_id]]
        q = [_row_q(problem, values, o, row, pos, mapping) for pos, row in part.iterrows()]
        q = np.array(q, dtype=object).reshape(len(part), len(o.q), 2)
        blocks.append(Block(index[obs_id], part.index.to_numpy(),
                            part["time"].to_numpy(dtype=float),
                            part["measurement"].to_numpy(dtype=float),
                            Sourced(q[:, :, 0].astype(float), q[:, :, 1].astype(np.int64))))
    return blocks


def simulations(problem: Problem):
    """(the measurement table with "" for no pre-equilibration, its simulations as a table
    of (simulationConditionId, preequilibrationConditionId), petab's parameter mapping of
    each)."""
    import petab.v1 as petab
    pp = problem.petab
    table = pp.measurement_df.reset_index(drop=True)
    if "preequilibrationConditionId" not in table.columns:
        table["preequilibrationConditionId"] = ""
    table["preequilibrationConditionId"] = [
        "" if is_missing(v) else v for v in table["preequilibrationConditionId"]]
    sims = table[["simulationConditionId", "preequilibrationConditionId"]] \
        .drop_duplicates().reset_index(drop=True)
    plain = table.drop(columns=[c for c in ("observableParameters", "noiseParameters")
                                if c in table.columns])
    with quiet():
        mappings = petab.get_optimization_to_simulation_parameter_mapping(
            condition_df=pp.condition_df, measurement_df=plain, parameter_df=pp.parameter_df,
            observable_df=pp.observable_df, model=pp.model, warn_unmapped=False,
            simulation_conditions=sims)
    return table, sims, [(m[0], m[1]) for m in mappings]


def carries_over(conds: list[Condition]) -> bool:
    """True when every pre-equilibration maps each model parameter it estimates to the same
    estimated parameter as its simulation condition (then dc0/dx factors through the
    simulation's parameters, see petab_objective)."""
    for cond in conds:
        if cond.p_pre is not None:
            pre, sim = cond.p_pre.index, cond.p_sim.index
            if np.any((pre >= 0) & (pre != sim)):
                return False
    return True


def conditions(problem: Problem, model: Model, values: Values, obs: list[Observable],
               table, sims, mappings) -> list[Condition]:
    """Every simulation of the problem with its parameters and measurements."""
    out = []
    for (sim, pre), (map_pre, map_sim) in zip(sims.itertuples(index=False), mappings):
        rows = table[(table["simulationConditionId"] == sim)
                     & (table["preequilibrationConditionId"] == pre)]
        out.append(Condition(
            sim, pre, _model_parameters(problem, model, values, map_sim, sim),
            _model_parameters(problem, model, values, map_pre, pre) if pre else None,
            _initial_overrides(problem, model, values, sim),
            _initial_overrides(problem, model, values, pre) if pre else {},
            _blocks(problem, values, obs, rows, map_sim)))
    return out


def check_estimated_used(problem: Problem, values: Values, conds: list[Condition]) -> None:
    """A ModelError for an estimated parameter that reaches neither a model parameter nor
    an observable or noise formula (the model defines it by an expression)."""
    used = set()
    for cond in conds:
        for sourced in [cond.p_sim, cond.p_pre] + [b.q for b in cond.blocks]:
            if sourced is not None:
                used |= set(sourced.index[sourced.index >= 0].ravel().tolist())
    unused = [pid for k, pid in enumerate(values.ids) if k not in used]
    if unused:
        raise ModelError(f"estimated parameter(s) {', '.join(unused)} reach no rate, initial "
                         "value or formula: the model defines them by an expression (an "
                         "initial assignment or rule), so they cannot be estimated",
                         file=str(problem.yaml))
