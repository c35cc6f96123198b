"""The calibration file of a scene (docs/guide/scene-calibration.md): which scene, which of its
keys are estimated, and the measurements (a PEtab measurement table or inline arrays), every key
checked on load. Errors are ``SceneError``s naming the file and the key (or the table's file and
line); the scene itself is checked by its own schema, with each estimated key at its bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from netdsl.calibration.likelihood import DISTRIBUTIONS, TRANSFORMATIONS
from netdsl.calibration.objective import Estimated
from netdsl.calibration.scales import SCALES, to_scale
from netdsl.errors import NetdslError, SceneError
from netdsl.scene.check import suggestion
from netdsl.scene.schema import read_toml, setting_text

KEYS = ("scene", "settings", "parameters", "observables", "measurements", "data", "gradient",
        "step")
PARAMETER_KEYS = ("scale", "lower", "upper", "nominal")
OBSERVABLE_KEYS = ("measure", "z")
DATA_KEYS = ("time", "measurement", "sigma", "transformation", "distribution")
#: tube measures at a reference Z (mm), from the displacement of each output time
MEASURES = ("thickness", "inner_radius")
GRADIENTS = ("forward", "central")
#: the truncation error of each scheme relative to the derivative, per unit of δ (forward) or
#: δ² (central), measured on the coarse aneurysm case (docs/guide/scene-calibration.md)
TRUNCATION = {"forward": 0.5, "central": 0.4}
#: the measurement-table columns read; PEtab's others must be empty (one condition, fixed noise)
COLUMNS = ("observableId", "time", "measurement", "noiseParameters", "observableTransformation",
           "noiseDistribution", "simulationConditionId", "datasetId", "replicateId")
REQUIRED = ("observableId", "time", "measurement", "noiseParameters")
REFUSED = ("preequilibrationConditionId", "observableParameters")


@dataclass(frozen=True)
class Measurements:
    """Per measurement [m]: observable id, time (year), value, sigma, transformation and
    noise distribution; ``table`` the PEtab measurement table (a pandas DataFrame)."""

    observable: tuple[str, ...]
    time: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    transformation: tuple[str, ...]
    distribution: tuple[str, ...]
    table: object


@dataclass(frozen=True)
class Calibration:
    """A checked calibration file: the scene (absolute path) and its fixed settings (key ->
    TOML text), the estimated keys (``estimated.names``), the tube measures by observable id
    (id -> (measure, Z mm)), the measurements, the difference scheme and its relative step."""

    path: Path
    scene: str
    settings: dict
    estimated: Estimated
    observables: dict
    measurements: Measurements
    gradient: str
    step: float


def _leaves(table: dict, prefix: str, stop) -> dict:
    """{dotted key: value} of a nested table, down to the values for which stop(value) holds."""
    out = {}
    for name, value in table.items():
        key = f"{prefix}{name}"
        if isinstance(value, dict) and not stop(value):
            out.update(_leaves(value, key + ".", stop))
        else:
            out[key] = value
    return out


def _unknown(table: dict, allowed, file: str, prefix: str) -> None:
    for name in table:
        if name not in allowed:
            raise SceneError("unknown key" + suggestion(name, allowed, prefix)
                             + f" (keys: {', '.join(allowed)})", file=file,
                             key=prefix + name)


def _number(table: dict, name: str, file: str, key: str, default=None) -> float:
    value, full = table.get(name, default), f"{key}.{name}" if key else name
    if value is None:
        raise SceneError("required", file=file, key=full)
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise SceneError(f"expected a finite number, got {value!r}", file=file, key=full)
    return float(value)


def _choice(value, choices, file: str, key: str) -> str:
    if value not in choices:
        raise SceneError(f"{value!r} is not one of {', '.join(choices)}"
                         + suggestion(str(value), choices), file=file, key=key)
    return value


def _parameter(table, key: str, file: str) -> tuple[str, float, float, float]:
    """(scale, lower, upper, nominal) of one estimated key, the values linear."""
    where = f"parameters.{key}"
    if not isinstance(table, dict):
        raise SceneError("expected a table (scale, lower, upper, nominal)", file=file,
                         key=where)
    _unknown(table, PARAMETER_KEYS, file, where + ".")
    scale = _choice(table.get("scale", "log10"), SCALES, file, where + ".scale")
    lower, upper = (_number(table, n, file, where) for n in ("lower", "upper"))
    nominal = _number(table, "nominal", file, where, default=math.sqrt(abs(lower * upper))
                      if scale != "lin" else 0.5 * (lower + upper))
    if not lower < upper:
        raise SceneError(f"lower ({lower:g}) must be below upper ({upper:g})", file=file,
                         key=where)
    if scale != "lin" and lower <= 0:
        raise SceneError(f"a {scale} scale needs lower > 0 (got {lower:g})", file=file,
                         key=where + ".lower")
    if not lower <= nominal <= upper:
        raise SceneError(f"nominal {nominal:g} lies outside [{lower:g}, {upper:g}]",
                         file=file, key=where + ".nominal")
    return scale, lower, upper, nominal


def _estimated(raw: dict, file: str) -> Estimated:
    """The [parameters.KEY] tables (a dotted scene key may be written nested or quoted)."""
    tables = _leaves(raw.get("parameters") or {}, "",
                     lambda t: any(not isinstance(v, dict) for v in t.values()) or not t)
    if not tables:
        raise SceneError("no parameter to estimate: add a [parameters.KEY] table per "
                         "estimated scene key or model parameter", file=file, key="parameters")
    rows = [_parameter(table, key, file) for key, table in tables.items()]
    scales = tuple(r[0] for r in rows)
    on_scale = [to_scale([r[i] for r in rows], scales) for i in (1, 2, 3)]
    return Estimated(tuple(tables), scales, *on_scale)


def _settings(raw: dict, file: str, estimated: Estimated) -> dict:
    """[settings]: fixed scene overrides, dotted key -> TOML text."""
    settings = {k: setting_text(v, f"settings.{k}", file)
                for k, v in _leaves(raw.get("settings") or {}, "", lambda t: False).items()}
    for key in estimated.names:
        if key in settings:
            raise SceneError(f"{key} is estimated ([parameters.{key}]) and fixed here",
                             file=file, key=f"settings.{key}")
    return settings


def _observables(raw: dict, file: str) -> dict:
    """[observables.NAME] measure = "thickness" | "inner_radius", z = Z (mm)."""
    out = {}
    for name, table in (raw.get("observables") or {}).items():
        where = f"observables.{name}"
        if not isinstance(table, dict):
            raise SceneError("expected a table (measure, z)", file=file, key=where)
        _unknown(table, OBSERVABLE_KEYS, file, where + ".")
        measure = _choice(table.get("measure"), MEASURES, file, where + ".measure")
        out[name] = (measure, _number(table, "z", file, where))
    return out


def _check_scene(cal_file: str, scene: str, settings: dict, estimated: Estimated):
    """The scene with its settings, and with every estimated key at its lower bound, upper
    bound and nominal value, checked by the scene's own schema; returns the scene with the
    settings alone (its own values of the estimated keys)."""
    from netdsl.scene.schema import load_scene
    from netdsl.sweep import blamed

    if not Path(scene).is_file():
        raise SceneError(f"no such scene file: {scene}", file=cal_file, key="scene")
    base = load_scene(scene, settings)
    linear = [estimated.linear(v) for v in (estimated.lower, estimated.upper,
                                           estimated.nominal)]
    for values in linear:
        for key, v in zip(estimated.names, values):
            try:
                load_scene(scene, {**settings, key: repr(float(v))})
            except NetdslError as err:
                raise blamed(f"{cal_file}: [parameters.{key}]", [key], err) from None
    return base


def _inline(raw: dict, file: str):
    """[data.OBSERVABLE] time = [...], measurement = [...], sigma = s or [...], optional
    transformation and distribution: the measurement table (a DataFrame)."""
    import pandas as pd

    frames, where_rows = [], []
    for name, table in raw["data"].items():
        where = f"data.{name}"
        if not isinstance(table, dict):
            raise SceneError("expected a table (time, measurement, sigma)", file=file, key=where)
        _unknown(table, DATA_KEYS, file, where + ".")
        columns = {}
        for key in ("time", "measurement", "sigma"):
            value = table.get(key)
            if value is None:
                raise SceneError("required", file=file, key=f"{where}.{key}")
            columns[key] = value if isinstance(value, list) else [value]
        n = len(columns["time"])
        if len(columns["sigma"]) == 1:
            columns["sigma"] = columns["sigma"] * n
        if len(columns["measurement"]) != n or len(columns["sigma"]) != n:
            raise SceneError(f"time, measurement and sigma need one length (got {n}, "
                             f"{len(columns['measurement'])}, {len(columns['sigma'])})",
                             file=file, key=where)
        frames.append(pd.DataFrame({
            "observableId": name, "time": columns["time"],
            "measurement": columns["measurement"], "noiseParameters": columns["sigma"],
            "observableTransformation": table.get("transformation", "lin"),
            "noiseDistribution": table.get("distribution", "normal")}))
        where_rows += [f"{file}: [{where}] entry {k + 1}" for k in range(n)]
    return pd.concat(frames, ignore_index=True).astype(str), where_rows


def _table(path: Path):
    """The measurement TSV as text columns, and where each row is (FILE:LINE)."""
    import pandas as pd

    try:
        df = pd.read_csv(path, sep="\t", dtype=str, keep_default_na=False)
    except (OSError, ValueError) as err:
        raise NetdslError(f"{path}: error: cannot read the measurement table: {err}") from None
    df.columns = [c.strip() for c in df.columns]
    for column in df.columns:
        if column in REFUSED and (df[column].str.strip() != "").any():
            raise NetdslError(f"{path}: error: column {column} is not supported by a scene "
                              "calibration (one condition: the scene with its settings; "
                              "noise parameters are numbers)")
        if column not in COLUMNS and column not in REFUSED:
            raise NetdslError(f"{path}: error: unknown column {column!r}"
                              + suggestion(column, COLUMNS) + f" (columns: {', '.join(COLUMNS)})")
    for column in REQUIRED:
        if column not in df.columns:
            raise NetdslError(f"{path}: error: missing column {column!r} (required: "
                              f"{', '.join(REQUIRED)})")
    if "simulationConditionId" in df.columns and df["simulationConditionId"].nunique() > 1:
        raise NetdslError(f"{path}: error: simulationConditionId has several values; a scene "
                          "calibration has one condition (the scene with its settings)")
    return df, [f"{path}:{i + 2}" for i in range(len(df))]


def _float(text: str, where: str, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise NetdslError(f"{where}: error: {column} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise NetdslError(f"{where}: error: {column} must be finite (got {text!r})")
    return value


def default_step(gradient: str, scene) -> float:
    """The relative step δ where truncation (TRUNCATION) and the runs' noise balance: the
    noise ε is the scene's innermost relative tolerance (solver.newton_rtol; with iterated
    two-way coupling also coupling.tolerance); forward differences err by c δ + 2ε/δ (least
    at δ = sqrt(2ε/c)), central ones by c δ² + ε/δ (least at δ = (ε/2c)^(1/3))."""
    eps = scene["solver.newton_rtol"]
    if scene["coupling.iterations"] > 1:
        eps = max(eps, scene["coupling.tolerance"])
    c = TRUNCATION[gradient]
    return math.sqrt(2.0 * eps / c) if gradient == "forward" else (eps / (2.0 * c)) ** (1 / 3)


def _is_output_time(t: float, end: float, every: float) -> bool:
    """t (year) is written by a run to ``end`` with outputs every ``every`` (and at end)."""
    tol = 1e-9 * max(1.0, end)
    return -tol <= t <= end + tol and (abs(round(t / every) * every - t) <= tol
                                       or abs(t - end) <= tol)


def _rows(df, where: list[str], ids, end: float, every: float) -> Measurements:
    """The checked rows of a measurement table (text columns)."""
    get = lambda column, i, default: (df[column].iloc[i].strip()          # noqa: E731
                                      if column in df.columns else "") or default
    obs, time, value, sigma, trans, dist = [], [], [], [], [], []
    for i in range(len(df)):
        name = get("observableId", i, "")
        if name not in ids:
            raise NetdslError(f"{where[i]}: error: unknown observable {name!r}"
                              + suggestion(name, ids) + " (a summary.csv column or an "
                              "[observables] name)")
        t = _float(get("time", i, ""), where[i], "time")
        if not _is_output_time(t, end, every):
            raise NetdslError(f"{where[i]}: error: time {t:g} is not an output time of the "
                              f"scene (time.output_every = {every:g}, time.end = {end:g})")
        m = _float(get("measurement", i, ""), where[i], "measurement")
        s = _float(get("noiseParameters", i, ""), where[i], "noiseParameters (sigma)")
        if not s > 0:
            raise NetdslError(f"{where[i]}: error: noiseParameters (sigma) must be > 0")
        tr = get("observableTransformation", i, "lin")
        di = get("noiseDistribution", i, "normal")
        for text, choices, column in ((tr, TRANSFORMATIONS, "observableTransformation"),
                                      (di, DISTRIBUTIONS, "noiseDistribution")):
            if text not in choices:
                raise NetdslError(f"{where[i]}: error: {column} {text!r} is not one of "
                                  f"{', '.join(choices)}" + suggestion(text, choices))
        if tr != "lin" and not m > 0:
            raise NetdslError(f"{where[i]}: error: measurement {m:g} must be > 0 under the "
                              f"{tr} transformation")
        obs.append(name), time.append(t), value.append(m), sigma.append(s)
        trans.append(tr), dist.append(di)
    return Measurements(tuple(obs), np.array(time), np.array(value), np.array(sigma),
                        tuple(trans), tuple(dist), df)


def _observable_ids(base, observables: dict, file: str) -> list[str]:
    """The summary.csv columns of the scene and the tube measures' names (checked)."""
    from netdsl.meshes import builtin_mesh
    from netdsl.sensitivity import summary_columns_of

    columns = [c for c in (summary_columns_of(base) or []) if c != "t"]
    if observables and base["mesh.builtin"] != "tube":
        raise SceneError("tube measures need the built-in tube mesh (mesh.builtin = "
                         "\"tube\")", file=file, key=f"observables.{next(iter(observables))}")
    fields = base["output.fields"]
    if observables and fields is not None and "u" not in fields:
        raise SceneError("tube measures read the displacement: add \"u\" to output.fields",
                         file=file, key=f"observables.{next(iter(observables))}")
    z = builtin_mesh("tube", "coarse").points[:, 2] if observables else None
    for name, (_, at) in observables.items():
        if name in columns:
            raise SceneError(f"{name} is a column of summary.csv: choose another name",
                             file=file, key=f"observables.{name}")
        if not z.min() <= at <= z.max():
            raise SceneError(f"z = {at:g} lies outside the tube (Z from {z.min():g} to "
                             f"{z.max():g} mm)", file=file, key=f"observables.{name}.z")
    return columns + list(observables)


def read_calibration(path: str | Path) -> Calibration:
    """Read and check a calibration file (module docstring)."""
    path = Path(path).absolute()
    file = str(path)
    raw = read_toml(path, "calibration file")
    _unknown(raw, KEYS, file, "")
    for key in ("settings", "parameters", "observables", "data"):
        if key in raw and not isinstance(raw[key], dict):
            raise SceneError(f"expected a table: write [{key}] and its keys below it",
                             file=file, key=key)
    if not isinstance(raw.get("scene"), str):
        raise SceneError("required: the scene file (a path relative to this file)", file=file,
                         key="scene")
    scene = str((path.parent / raw["scene"]).resolve())
    estimated = _estimated(raw, file)
    settings = _settings(raw, file, estimated)
    observables = _observables(raw, file)
    gradient = _choice(raw.get("gradient", "forward"), GRADIENTS, file, "gradient")
    base = _check_scene(file, scene, settings, estimated)
    step = _number(raw, "step", file, "", default=default_step(gradient, base))
    if not 0 < step < 0.5:
        raise SceneError(f"the relative step must lie in (0, 0.5), got {step:g}", file=file,
                         key="step")
    ids = _observable_ids(base, observables, file)
    if ("measurements" in raw) == ("data" in raw):
        raise SceneError("give the measurements once: measurements = \"TABLE.tsv\" or "
                         "[data.OBSERVABLE] tables", file=file, key="measurements")
    if "data" in raw:
        if not raw["data"]:
            raise SceneError("expected [data.OBSERVABLE] tables", file=file, key="data")
        df, where = _inline(raw, file)
    else:
        df, where = _table(path.parent / str(raw["measurements"]))
    if len(df) == 0:
        raise SceneError("no measurements", file=file, key="measurements")
    data = _rows(df, where, ids, base["time.end"], base["time.output_every"])
    return Calibration(path, scene, settings, estimated, observables, data, gradient, step)
