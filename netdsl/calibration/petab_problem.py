"""A PEtab v1 problem read and checked: the YAML file, the model file it names, and the four
tables (conditions, observables, measurements, parameters), read with the ``petab`` package.

Every refusal is a ``ModelError`` naming the file and, for a table, the line of the offending
row (line 1 is the header): a missing column, an unknown observable or condition, a
non-positive measurement under a log transformation, a bad scale or bounds, features netdsl
does not support, and any error of ``petab.v1.lint_problem`` (the first, with the count of
the rest).
"""

from __future__ import annotations

import contextlib
import logging
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from netdsl.calibration.likelihood import DISTRIBUTIONS, TRANSFORMATIONS
from netdsl.calibration.scales import SCALES
from netdsl.errors import ModelError
from netdsl.network.model import Network

MEASUREMENT_COLUMNS = ("observableId", "simulationConditionId", "time", "measurement")


@dataclass
class Problem:
    """What the objective needs: the petab Problem (tables as DataFrames), the netdsl Network
    of the model, the model's id -> netdsl name map, and where things came from."""

    yaml: Path
    petab: object                 # petab.v1.Problem
    network: Network
    names: dict[str, str]         # model id -> netdsl name (ids that are not renamed too)
    model_file: Path
    measurement_files: tuple[Path, ...]

    def name(self, model_id: str) -> str:
        return self.names.get(model_id, model_id)


@contextlib.contextmanager
def quiet():
    """petab's calls without the deprecation warnings of its pandas use (not the user's)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        warnings.filterwarnings("ignore", message=".*(float_precision|inplace).*")
        yield


def _fail(message: str, file, line: int | None = None, hint: str | None = None) -> ModelError:
    return ModelError(message, file=str(file), line=line, hint=hint)


def _read_yaml(path: Path) -> dict:
    import yaml
    try:
        config = yaml.safe_load(path.read_text())
    except OSError as err:
        raise _fail(f"cannot read the PEtab problem: {err.strerror}", path) from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise _fail(f"not valid YAML: {getattr(err, 'problem', err)}", path,
                    mark.line + 1 if mark else None) from None
    if not isinstance(config, dict):
        raise _fail("a PEtab problem file must be a YAML mapping (format_version, "
                    "parameter_file, problems)", path)
    return config


def _files(entry: dict, key: str, path: Path) -> list[Path]:
    value = entry.get(key) or []
    value = [value] if isinstance(value, str) else value
    return [path.parent / v for v in value]


def _model_file(config: dict, path: Path) -> Path:
    """The one model file of the problem (SBML or .net); refusals name the YAML key."""
    if str(config.get("format_version", "")).split(".")[0] not in ("1", ""):
        raise _fail(f"format_version {config['format_version']}: netdsl reads PEtab v1 "
                    "problems", path, hint="convert the problem to PEtab v1")
    if config.get("extensions"):
        raise _fail(f"extensions: PEtab extensions ({', '.join(map(str, config['extensions']))}"
                    ") are not supported", path)
    problems = config.get("problems")
    if not isinstance(problems, list) or len(problems) != 1:
        raise _fail(f"problems: netdsl reads a problem with exactly one entry, found "
                    f"{len(problems) if isinstance(problems, list) else 0}", path)
    entry = problems[0]
    for model in (entry.get("model_files") or {}).values():
        language = model.get("language", "") if isinstance(model, dict) else ""
        if language != "sbml":
            raise _fail(f"problems[0].model_files: a model in language '{language}': netdsl "
                        "simulates SBML models (or a netdsl .net file in sbml_files)", path)
    for key in ("mapping_files", "model_files"):
        if entry.get(key):
            raise _fail(f"problems[0].{key}: not supported (netdsl reads PEtab v1 with "
                        "sbml_files)", path, hint="name the SBML model in sbml_files")
    models = _files(entry, "sbml_files", path)
    if len(models) != 1:
        raise _fail(f"problems[0].sbml_files: netdsl takes exactly one model, found "
                    f"{len(models)}", path, hint="several models are not supported")
    if not models[0].exists():
        raise _fail(f"problems[0].sbml_files: no such file {models[0]}", path)
    return models[0]


def _load_network(model: Path) -> tuple[Network, dict[str, str]]:
    """The model as a Network (SBML through netdsl's importer, or a .net file) and its
    id -> netdsl name map."""
    from netdsl.formats import convert, detect_format, network_from_text
    fmt = detect_format(model)
    if fmt not in ("sbml", "net"):
        raise _fail(f"a {fmt} model: PEtab problems need an SBML model (or a netdsl .net "
                    "file)", model)
    text = convert(model, fmt)
    network = network_from_text(text, str(model) if fmt == "net" else f"{model} (as .net)",
                                model.stem)
    names = {original: name for name, original in network.display_names.items()}
    return network, names


def _read_table(file: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(file, sep="\t", dtype=str, keep_default_na=False)
    except (OSError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise _fail(f"cannot read the table: {err}", file) from None


def number(text) -> float | None:
    """``text`` as a float, or None where it is not a number."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _check_measurements(file: Path, observables: pd.DataFrame,
                        conditions: set[str]) -> None:
    """Columns, ids, numbers and log-transformed values of one measurement table."""
    df = _read_table(file)
    missing = [c for c in MEASUREMENT_COLUMNS if c not in df.columns]
    if missing:
        raise _fail(f"the measurement table has no column {', '.join(map(repr, missing))}",
                    file, 1, hint="PEtab needs " + ", ".join(MEASUREMENT_COLUMNS))
    transformation = observables.get("observableTransformation")
    for i, row in df.iterrows():
        line = int(i) + 2
        obs = row["observableId"]
        if obs not in observables.index:
            raise _fail(f"observableId '{obs}' is not in the observable table", file, line,
                        hint=_close(obs, observables.index))
        for key in ("simulationConditionId", "preequilibrationConditionId"):
            cid = row.get(key, "")
            if (cid or key == "simulationConditionId") and cid not in conditions:
                raise _fail(f"{key} '{cid}' is not in the condition table", file, line,
                            hint=_close(cid, conditions))
        for key in ("time", "measurement"):
            value = number(row[key])
            if value is None or math.isnan(value):
                raise _fail(f"{key} '{row[key]}' is not a number", file, line)
        t = float(row["time"])
        if t < 0:
            raise _fail(f"time {t:g} is negative", file, line)
        kind = transformation.get(obs, "") if transformation is not None else ""
        if kind in ("log", "log10") and float(row["measurement"]) <= 0:
            raise _fail(f"measurement {row['measurement']} of observable '{obs}' is not "
                        f"positive, but the observable has a {kind} transformation", file,
                        line)


def _close(name: str, known) -> str:
    from netdsl.network.semantics import suggestion
    hint = suggestion(name, list(known))
    return (hint + " " if hint else "") + "known: " + ", ".join(sorted(known)[:12])


def _check_parameters(file: Path) -> None:
    """Scales, bounds and estimate flags of the parameter table, row by row."""
    df = _read_table(file)
    for key in ("parameterId", "parameterScale", "lowerBound", "upperBound", "estimate"):
        if key not in df.columns:
            raise _fail(f"the parameter table has no column '{key}'", file, 1)
    for i, row in df.iterrows():
        line, pid = int(i) + 2, row["parameterId"]
        if row["parameterScale"] not in SCALES:
            raise _fail(f"parameter '{pid}': parameterScale '{row['parameterScale']}' is not "
                        f"one of {', '.join(SCALES)}", file, line)
        if row["estimate"] not in ("0", "1"):
            raise _fail(f"parameter '{pid}': estimate '{row['estimate']}' must be 0 or 1",
                        file, line)
        if row["estimate"] == "0":
            continue
        lower, upper = number(row["lowerBound"]), number(row["upperBound"])
        if lower is None or upper is None or not lower < upper:
            raise _fail(f"parameter '{pid}': bounds [{row['lowerBound']}, "
                        f"{row['upperBound']}] must be numbers with lowerBound < upperBound",
                        file, line)
        if row["parameterScale"] != "lin" and lower <= 0:
            raise _fail(f"parameter '{pid}': lowerBound {lower:g} must be positive on the "
                        f"{row['parameterScale']} scale", file, line)


def _lint(problem, path: Path) -> None:
    """petab.v1.lint_problem; its first error (with the count of the rest) as a ModelError."""
    import petab.v1 as petab
    errors: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record):
            if record.levelno >= logging.ERROR and record.getMessage() != "Not OK":
                errors.append(record.getMessage())

    logger = logging.getLogger("petab")
    handler = Collect()
    logger.addHandler(handler)
    propagate, logger.propagate = logger.propagate, False
    try:
        with quiet():
            failed = petab.lint_problem(problem)
    except Exception as err:  # noqa: BLE001 - a check of petab's that raises instead of logging
        failed = True
        errors.insert(0, f"{type(err).__name__}: {err}")
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate
    if failed:
        first = _one_line(errors[0]) if errors else "the problem is not valid"
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise _fail(f"petab lint: {first}{more}", path)


def _petab_problem(config: dict, path: Path, model: Path, network: Network):
    """petab.v1.Problem of the YAML; a .net model is handed to petab as its SBML export."""
    import petab.v1 as petab
    if model.suffix != ".net":
        return _from_yaml(petab, config, path)
    from petab.v1.models.sbml_model import SbmlModel

    from netdsl.formats.export import to_sbml
    entry = config["problems"][0]

    def tables(read, key, where=entry):
        files = [str(f) for f in _files(where, key, path)]
        return petab.core.concat_tables(files, read) if files else None
    try:
        with quiet():
            return petab.Problem(
                model=SbmlModel.from_string(to_sbml(network)),
                condition_df=tables(petab.get_condition_df, "condition_files"),
                measurement_df=tables(petab.get_measurement_df, "measurement_files"),
                observable_df=tables(petab.get_observable_df, "observable_files"),
                parameter_df=petab.get_parameter_df(
                    [str(f) for f in _files(config, "parameter_file", path)]))
    except Exception as err:  # noqa: BLE001 - petab's reader errors reach the user as one line
        raise _fail(f"petab could not read the problem: {type(err).__name__}: "
                    f"{_one_line(str(err))}", path) from None


def _from_yaml(petab, config: dict, path: Path):
    """petab.v1.Problem.from_yaml of config (files relative to path's folder); its errors
    as one line naming path."""
    try:
        with quiet():
            return petab.Problem.from_yaml(config, base_path=str(path.parent))
    except Exception as err:  # noqa: BLE001 - petab's reader errors reach the user as one line
        raise _fail(f"petab could not read the problem: {type(err).__name__}: "
                    f"{_one_line(str(err))}", path) from None


def _one_line(text: str, limit: int = 300) -> str:
    """petab's message (which may span lines) as one line of at most ``limit`` characters."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def read_problem(path) -> Problem:
    """The checked problem of the PEtab YAML file at ``path``."""
    path = Path(path)
    config = _read_yaml(path)
    model = _model_file(config, path)
    network, names = _load_network(model)
    entry = config["problems"][0]
    observables = pd.concat([_read_table(f) for f in _files(entry, "observable_files", path)])
    if "observableId" not in observables.columns:
        raise _fail("the observable table has no column 'observableId'",
                    _files(entry, "observable_files", path)[0], 1)
    observables = observables.set_index("observableId")
    conditions = set().union(*(_read_table(f).get("conditionId", pd.Series(dtype=str))
                               for f in _files(entry, "condition_files", path)))
    measurement_files = _files(entry, "measurement_files", path)
    for file in measurement_files:
        _check_measurements(file, observables, conditions)
    for file in _files(config, "parameter_file", path):
        _check_parameters(file)
    problem = _petab_problem(config, path, model, network)
    _lint(problem, path)
    _check_supported(problem, path)
    return Problem(path, problem, network, names, model, tuple(measurement_files))


def _check_supported(problem, path: Path) -> None:
    """Noise distributions and transformations netdsl implements."""
    for obs, row in problem.observable_df.iterrows():
        kind, noise = observable_kind(row)
        if kind not in TRANSFORMATIONS or noise not in DISTRIBUTIONS:
            raise _fail(f"observable '{obs}': {kind} {noise} noise is not supported (netdsl "
                        f"has {', '.join(DISTRIBUTIONS)} on {', '.join(TRANSFORMATIONS)})",
                        path)


def observable_kind(row) -> tuple[str, str]:
    """(transformation, distribution) of an observable-table row, PEtab's defaults filled."""
    kind, noise = row.get("observableTransformation", "lin"), row.get("noiseDistribution",
                                                                      "normal")
    kind = kind if isinstance(kind, str) and kind else "lin"
    noise = noise if isinstance(noise, str) and noise else "normal"
    return kind, noise


def is_missing(value) -> bool:
    """True for an empty or NaN table entry."""
    return value is None or (isinstance(value, str) and not value.strip()) or \
        (isinstance(value, float) and np.isnan(value))
