"""Scenes: TOML files describing one simulation, validated on load.

A scene names the `.net` model (path relative to the scene file), the mesh, the material, the
growth law, boundary conditions, time stepping, outputs, backend and parameter overrides.
Every key is checked against `SCHEMA`: an unknown key, a wrong type or an impossible value is a
SceneError naming the dotted key, before any work starts. Units: mm, MPa, year.
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from netdsl.backend import BackendUnavailable, available_backends, backend_class
from netdsl.errors import NetdslError, SceneError

NUMBER = (int, float)
REQUIRED = object()
"""The default of a key that must be given."""


class Key(NamedTuple):
    """One scene key: accepted type(s), default (REQUIRED: must be given), unit and meaning.

    A tuple, so ``spec[0]`` is the type and ``spec[1]`` the default."""

    types: Any
    default: Any
    unit: str = ""
    doc: str = ""


# Nested dicts are sections; "*" stands for any key of that section.
SCHEMA: dict[str, Any] = {
    "model": Key(str, REQUIRED, "", "the `.net` model file, relative to the scene file"),
    "backend": Key(str, "skfem", "", "finite-element backend (`skfem`, `dolfinx` or one "
                   "registered by a package); `--backend` overrides it"),
    "output": Key(str, "runs/out", "", "output folder, relative to the scene file (`--out` "
                  "overrides it, relative to the working folder)"),
    "title": Key(str, "", "", "free text"),
    "parameters": {"*": Key(NUMBER, None, "model's", "a model parameter's value (`--set "
                            "NAME=VALUE` overrides it); the name must be a `param` of the "
                            "model")},
    "mesh": {
        "builtin": Key(str, None, "", "built-in mesh: `graft` (quarter unit cube, 0.5 x 0.5 x "
                       "1 mm) or `tube` (octant of a tube, radii 0.5-0.65 mm, length 3 mm); "
                       "exactly one of `builtin` and `file`"),
        "file": Key(str, None, "", "a meshio-readable tetrahedral mesh (mm), relative to the "
                    "scene file; surfaces named as in *File meshes* below"),
        "resolution": Key((str, int), "reference", "", "built-in mesh level: `coarse`, "
                          "`reference`, `fine` or 1..6 (built-in meshes only); `--resolution` "
                          "overrides it"),
        "divisions": Key(list, None, "", "explicit `[n1, n2, n3]` hexahedra (6 tets each) of "
                         "a built-in mesh, instead of `resolution` (built-in meshes only)"),
        "bias": Key(str, "none", "", "`none` or `center`: grade a built-in mesh "
                    "geometrically, finest at the axis and the top (graft) or at z = 0 (tube)"),
        "bias_ratio": Key(NUMBER, None, "", "largest/smallest cell size of the graded mesh, "
                          "1..1000 (default: the mesh's own)"),
        "element_order": Key(int, 2, "", "displacement element: 1 (P1) or 2 (P2)"),
    },
    "material": {
        "model": Key(str, None, "", "built-in strain energy: `neo-hookean` (default), "
                     "`mooney-rivlin` (c1, c2, K) or `holzapfel-gasser-ogden` (c1, K, k1, k2, "
                     "kappa; fibres a0, b0); or give `energy`"),
        "energy": Key(str, None, "MPa", "a strain energy per unit intermediate volume in I1, "
                      "I2, J, I4, I6, I8 of Ce and the table's parameters, e.g. `c1*(I1 - 3) - "
                      "2*c1*log(J) + K/2*log(J)^2`; zero and stress-free at F = I"),
        "a0": Key((list, str), None, "", "first fibre direction (I4): three numbers or "
                  "expressions of X, Y, Z, or `circumferential`, `axial`, `radial`, "
                  "`helical:ANGLE` (degrees; b0 then defaults to `helical:-ANGLE`)"),
        "b0": Key((list, str), None, "", "second fibre direction (I6), as a0"),
        "prestretch": Key(NUMBER, 1.0, "", "stretch of the tissue's natural state into the "
                          "reference (mesh) configuration along `prestretch_direction`, e.g. an "
                          "artery held at its in vivo axial stretch; 1: none, 0.2..5"),
        "prestretch_direction": Key((list, str), [0.0, 0.0, 1.0], "", "direction of "
                                    "`prestretch`, as growth.direction"),
        "c1": Key(NUMBER, 1.6667, "MPa", "neo-Hookean shear parameter (shear modulus / 2), "
                  "> 0"),
        "K": Key(NUMBER, 1.0, "MPa", "bulk modulus of the volumetric penalty, > 0"),
        "*": Key(NUMBER, None, "", "a parameter of the model (c2, k1 MPa, k2, kappa) or of "
                 "`energy`, any name"),
    },
    "growth": {
        "tensor": Key(str, REQUIRED, "", "growth tensor: `line` (along `direction`), `area` "
                      "(across it, Jg = theta), `transverse` (stretch theta in both "
                      "directions across it, Jg = theta^2) or `volume` (Fg = theta I); "
                      "`growth.type` is accepted as its older spelling (not both)"),
        "direction": Key((list, str), [0.0, 0.0, 1.0], "", "growth direction (normalized): "
                         "three numbers, three expressions of X, Y, Z, or `circumferential`, "
                         "`axial`, `radial`, `helical:ANGLE` (built-in tube)"),
        "law": Key(str, None, "1/year", "theta' as an expression of `theta`, the driving "
                   "species (by name), `dc` (its rate), `tr_sigma`, `J` and the table's "
                   "parameters, instead of the band-pass law"),
        "species": Key(str, REQUIRED, "", "the solved species c_s driving growth"),
        "gain": Key(NUMBER, 1.0, "1/(unit of c_s)", "g in theta' = k(theta) g c_s'"),
        "k_min": Key(NUMBER, 0.0, "", "band-pass k(theta) = k_min + k_max [S((theta - "
                     "theta_a)/gamma) - S((theta + theta_a)/gamma)], S the logistic: the "
                     "floor"),
        "k_max": Key(NUMBER, 1.0, "", "band-pass k(theta): height of the band"),
        "theta_a": Key(NUMBER, -3.0, "", "band-pass k(theta): the band is theta_a < theta < "
                       "-theta_a (theta_a < 0)"),
        "gamma": Key(NUMBER, 0.3, "", "band-pass k(theta): width of its edges, > 0"),
        "update": Key(str, "explicit", "", "`explicit` (theta from the previous step's k) or "
                      "`implicit`"),
        "*": Key(NUMBER, None, "", "a parameter of `law`, any name"),
    },
    "boundary": {
        "rollers": {"*": Key(str, None, "", "surface = `x`, `y` or `z`: that displacement "
                             "component is zero on the surface (a roller/symmetry plane)")},
        "fixed": Key(list, [], "", "surfaces where the whole displacement is zero (clamped)"),
        "pressure": {
            "surface": Key(str, REQUIRED, "", "surface loaded by a follower pressure"),
            "value": Key(NUMBER, REQUIRED, "MPa", "the pressure (positive pushes into the "
                         "body)"),
            "ramp_steps": Key(int, 10, "", "load steps of the initial ramp, 1..10000"),
        },
    },
    "time": {
        "end": Key(NUMBER, REQUIRED, "year", "end time, > 0"),
        "dt": Key(NUMBER, REQUIRED, "year", "time step, 0 < dt <= end, end a whole multiple "
                  "of it, at most 1e6 steps; with time.rtol > 0 the first step"),
        "output_every": Key(NUMBER, None, "year", "output interval, a whole multiple of dt "
                            "(default: end; the last time is always written); with "
                            "time.rtol > 0 also the largest step"),
        "scheme": Key(str, "auto", "", "`euler` (the paper's first-order scheme: backward-Euler "
                      "chemistry, growth.update theta, fixed dt), `trbdf2` (second-order "
                      "TR-BDF2 chemistry, trapezoidal theta, Strang-split diffusion) or `auto` "
                      "(`trbdf2` when time.rtol > 0, else `euler`)"),
        "rtol": Key(NUMBER, 0.0, "", "target local error (relative, on the species and theta) "
                    "of each TR-BDF2 step, which is then chosen by error control (first step "
                    "dt, none longer than output_every); 0: fixed steps of dt"),
    },
    "coupling": {
        "iterations": Key(int, 1, "", "two-way: fixed-point iterations per step (1: plain "
                          "stagger; with time.rtol > 0 up to three more while the coupling's "
                          "error estimate exceeds the tolerance; with trbdf2 the first relaxed "
                          "by the loop gain last measured, the second on "
                          "Anderson-accelerated), 1..1000"),
        "tolerance": Key(NUMBER, 1e-6, "", "two-way: relative change of c that ends the "
                         "iteration, > 0"),
        "relaxation": Key(str, "aitken", "", "two-way, time.scheme = `euler`: `aitken` "
                          "(Aitken's delta-squared) or `none` (plain Picard); other than "
                          "`aitken` with `trbdf2` is an error"),
        "mechanics_every_step": Key(bool, False, "", "one-way: solve the mechanics every "
                                    "step, not only at output times"),
    },
    "solver": {
        "max_cuts": Key(int, 6, "", "halvings of a failed mechanics increment, 0..30"),
        "newton_rtol": Key(NUMBER, 1e-10, "", "Newton: relative residual tolerance, 0..1"),
        "newton_max_iterations": Key(int, 25, "", "Newton: iterations per solve, 1..1000"),
        "krylov": Key(int, 0, "", "Newton: GMRES iterations allowed on the kept factorization "
                      "of the tangent before a new one is made (0: none, modified Newton; pays "
                      "when a factorization costs more than ~30 back-substitutions), 0..100"),
    },
}
SECTIONS = {
    "parameters": "model parameter overrides",
    "mesh": "the mesh (built-in or from a file)",
    "material": "strain energy (compressible neo-Hookean by default) and fibre directions",
    "growth": "kinematic growth law (optional section: no growth without it)",
    "boundary": "boundary conditions",
    "boundary.rollers": "roller (symmetry) conditions",
    "boundary.pressure": "follower pressure (optional section)",
    "time": "time stepping",
    "coupling": "chemistry-mechanics coupling",
    "solver": "nonlinear solver",
}
OLDER_SPELLINGS = {"growth.type": "growth.tensor"}
"""Keys accepted under an older name (read as the new one; giving both is an error)."""
GROWTH_TENSORS = ("line", "area", "volume", "transverse")
BUILTIN_ONLY = ("resolution", "divisions", "bias", "bias_ratio")
OPTIONAL_SECTIONS = {"growth", "boundary.pressure"}
MAX_STEPS = 1e6
MAX_TETS = 2e7


@dataclass
class Scene:
    """A validated scene: `data` holds every key with defaults filled in."""

    path: Path
    data: dict[str, Any]

    def __getitem__(self, key: str) -> Any:
        value: Any = self.data
        for part in key.split("."):
            value = value[part]
        return value

    @property
    def model_path(self) -> Path:
        return (self.path.parent / self["model"]).resolve()

    @property
    def has_growth(self) -> bool:
        return self.data.get("growth") is not None


def _type_name(types) -> str:
    types = types if isinstance(types, tuple) else (types,)
    if tuple(types) == NUMBER:
        return "number"
    names = {"str": "string", "int": "integer", "bool": "boolean", "list": "list",
             "float": "number"}
    return " or ".join(names.get(t.__name__, t.__name__) for t in types)


def _default_text(key: str, spec: Key) -> str:
    if spec.default is REQUIRED:
        return "required"
    if spec.default is None:
        return "—"
    if isinstance(spec.default, bool):
        return f"`{str(spec.default).lower()}`"
    if isinstance(spec.default, str):
        return f'`"{spec.default}"`'
    return f"`{spec.default!r}`"


def reference_markdown() -> str:
    """The scene reference: one Markdown table row per key of SCHEMA (type, default, unit,
    meaning), sections in order. The README holds this text between marker comments and a
    test checks that it is current."""
    rows = ["| key | type | default | unit | meaning |", "|---|---|---|---|---|"]

    def walk(schema: dict, prefix: str) -> None:
        for key, spec in schema.items():
            dotted = prefix + ("NAME" if key == "*" else key)
            if isinstance(spec, dict):
                rows.append(f"| **[{dotted}]** | table | | | {SECTIONS.get(dotted, '')} |")
                walk(spec, dotted + ".")
            else:
                doc = spec.doc.replace("|", "\\|")
                rows.append(f"| `{dotted}` | {_type_name(spec.types)} | "
                            f"{_default_text(dotted, spec)} | {spec.unit} | {doc} |")

    walk(SCHEMA, "")
    return "\n".join(rows) + "\n"


REFERENCE_BEGIN = "<!-- scene-reference: generated by netdsl.scene.schema.write_reference -->"
REFERENCE_END = "<!-- /scene-reference -->"


def write_reference(readme: str | Path = "README.md") -> bool:
    """Replace the text between the reference markers in ``readme`` by
    :func:`reference_markdown`; returns whether it changed. Run
    ``python -c "from netdsl.scene.schema import write_reference; write_reference()"``
    after changing SCHEMA."""
    path = Path(readme)
    text = path.read_text(encoding="utf-8")
    head, sep, rest = text.partition(REFERENCE_BEGIN)
    _, sep2, tail = rest.partition(REFERENCE_END)
    if not sep or not sep2:
        raise NetdslError(f"{path}: the scene-reference markers are missing")
    new = f"{head}{REFERENCE_BEGIN}\n{reference_markdown()}{REFERENCE_END}{tail}"
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


def _check_type(value, types, key: str, file: str):
    types = types if isinstance(types, tuple) else (types,)
    if isinstance(value, bool) and bool not in types:
        ok = False
    else:
        ok = isinstance(value, types)
    if not ok:
        names = " or ".join(t.__name__ for t in types)
        raise SceneError(f"expected {names}, got {type(value).__name__} {value!r}", file=file,
                         key=key)
    if isinstance(value, float) and not math.isfinite(value):
        raise SceneError(f"value must be finite, got {value}", file=file, key=key)


def _fill(schema: dict, data: dict, prefix: str, file: str) -> dict:
    if not isinstance(data, dict):
        raise SceneError("expected a table", file=file, key=prefix.rstrip("."))
    out: dict[str, Any] = {}
    wildcard = schema.get("*")
    for key, value in data.items():
        if key not in schema and wildcard is None:
            known = ", ".join(k for k in schema if k != "*")
            raise SceneError(f"unknown key (known here: {known})", file=file, key=prefix + key)
        spec = schema.get(key, wildcard)
        if isinstance(spec, dict):
            out[key] = _fill(spec, value, f"{prefix}{key}.", file)
        else:
            _check_type(value, spec[0], prefix + key, file)
            out[key] = value
    for key, spec in schema.items():
        if key == "*" or key in out:
            continue
        if isinstance(spec, dict):
            if f"{prefix}{key}" in OPTIONAL_SECTIONS:
                out[key] = None
            else:
                out[key] = _fill(spec, {}, f"{prefix}{key}.", file)
        elif spec[1] is REQUIRED:
            raise SceneError("required key is missing", file=file, key=prefix + key)
        else:
            out[key] = copy.deepcopy(spec[1])
    return out


def _check_values(d: dict, file: str) -> None:
    def fail(key, message):
        raise SceneError(message, file=file, key=key)

    mesh = d["mesh"]
    if (mesh["builtin"] is None) == (mesh["file"] is None):
        fail("mesh", "give exactly one of mesh.builtin or mesh.file")
    if mesh["builtin"] not in (None, "graft", "tube"):
        fail("mesh.builtin", f"unknown built-in mesh {mesh['builtin']!r} (graft, tube)")
    if mesh["bias"] not in ("none", "center"):
        fail("mesh.bias", f"unknown bias {mesh['bias']!r} (none, center)")
    if mesh["divisions"] is not None and not (
            len(mesh["divisions"]) == 3 and all(isinstance(n, int) and n > 0
                                                for n in mesh["divisions"])):
        fail("mesh.divisions", "expected three positive integers")
    if mesh["bias_ratio"] is not None and not 1 <= mesh["bias_ratio"] <= 1e3:
        fail("mesh.bias_ratio", "must lie between 1 (uniform) and 1000")
    if mesh["divisions"] is not None and (
            any(isinstance(n, bool) for n in mesh["divisions"])
            or 6 * math.prod(mesh["divisions"]) > MAX_TETS):
        fail("mesh.divisions", f"expected three positive integers giving at most {MAX_TETS:g} "
                               "tetrahedra (6 per hexahedron)")
    for key in ("c1", "K"):
        if not d["material"][key] > 0:
            fail(f"material.{key}", "must be > 0")
    if not 0.2 <= d["material"]["prestretch"] <= 5:
        fail("material.prestretch", "must lie between 0.2 and 5 (1: no prestretch)")
    g = d["growth"]
    if g is not None:
        _check_tensor(g["tensor"], "growth.tensor", file)
        direction = g["direction"]
        numeric = isinstance(direction, list) and all(isinstance(x, NUMBER) and not isinstance(
            x, bool) for x in direction)   # fields and keywords: netdsl.mechanics.directions
        if numeric and (len(direction) != 3 or not 1e-150 < math.hypot(*direction) < 1e150):
            fail("growth.direction", "expected a non-zero vector of three numbers")
        if not g["gamma"] > 0:
            fail("growth.gamma", "must be > 0")
        if g["update"] not in ("explicit", "implicit"):
            fail("growth.update", "expected 'explicit' or 'implicit'")
    for surface, axis in d["boundary"]["rollers"].items():
        if axis not in ("x", "y", "z"):
            fail(f"boundary.rollers.{surface}", f"expected 'x', 'y' or 'z', got {axis!r}")
    p = d["boundary"]["pressure"]
    t = d["time"]
    if not t["end"] > 0:
        fail("time.end", "must be > 0")
    if not 0 < t["dt"] <= t["end"]:
        fail("time.dt", "must be > 0 and <= time.end")
    if t["end"] / t["dt"] > MAX_STEPS:
        fail("time.dt", f"time.end / time.dt = {t['end'] / t['dt']:.3g} steps; at most "
                        f"{MAX_STEPS:g} are allowed")
    if t["output_every"] is None:
        t["output_every"] = t["end"]
    if not t["dt"] <= t["output_every"] <= t["end"] + 1e-12:
        fail("time.output_every", "must lie between time.dt and time.end")
    ratio = t["output_every"] / t["dt"]
    if abs(ratio - round(ratio)) > 1e-9:
        fail("time.output_every", "must be a whole multiple of time.dt")
    limits = {"coupling.iterations": (1, 1000), "solver.max_cuts": (0, 30),
              "solver.newton_max_iterations": (1, 1000), "solver.krylov": (0, 100)}
    if p is not None:
        limits["boundary.pressure.ramp_steps"] = (1, 10000)
    for key, (low, high) in limits.items():
        section, name = key.rsplit(".", 1)
        value = d
        for part in section.split("."):
            value = value[part]
        if not low <= value[name] <= high:
            fail(key, f"must lie between {low} and {high}")
    if not 0 < d["solver"]["newton_rtol"] < 1:
        fail("solver.newton_rtol", "must lie between 0 and 1")
    if not d["coupling"]["tolerance"] > 0:
        fail("coupling.tolerance", "must be > 0")
    if d["mesh"]["element_order"] not in (1, 2):
        fail("mesh.element_order", "must be 1 (P1) or 2 (P2)")
    if d["coupling"]["relaxation"] not in ("aitken", "none"):
        fail("coupling.relaxation", f"must be \"aitken\" or \"none\", not "
                                    f"{d['coupling']['relaxation']!r}")


def _check_tensor(value, key: str, file: str) -> None:
    if value not in GROWTH_TENSORS:
        raise SceneError(f"unknown growth tensor {value!r} ({', '.join(GROWTH_TENSORS)})",
                         file=file, key=key)


def _read_older_spellings(raw: dict, file: str) -> dict:
    """`raw` with each key of OLDER_SPELLINGS renamed to its new name (in place of the old
    one, so the order of keys is kept). An old key next to its new one is a SceneError naming
    the old key; a growth tensor's value is checked here under the name the scene used."""
    for old, new in OLDER_SPELLINGS.items():
        section, name = old.split(".")
        table = raw.get(section)
        if not isinstance(table, dict) or name not in table:
            continue
        new_name = new.split(".")[1]
        if new_name in table:
            raise SceneError(f"give {new} only ({old} is its older spelling)", file=file,
                             key=old)
        _check_tensor(table[name], old, file)
        raw[section] = {new_name if k == name else k: v for k, v in table.items()}
    return raw


def parse_assignments(items: list[str], option: str = "--set") -> dict[str, str]:
    """['a=1', 'b=x'] -> {'a': '1', 'b': 'x'}; a malformed item is a NetdslError."""
    result = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise NetdslError(f"{option} {item!r}: expected NAME=VALUE")
        result[name.strip()] = value.strip()
    return result


def _check_backend(name: str, file: str) -> None:
    """The scene's backend must be registered, importable here and able to run scenes."""
    try:
        cls = backend_class(name)
    except BackendUnavailable as err:
        raise SceneError(str(err), file=file, key="backend") from None
    if not getattr(cls, "runs_scenes", True):
        raise SceneError(f"backend {name!r} cannot run a finite-element scene (it is for "
                         f"{getattr(cls, 'purpose', 'something else')}); registered: "
                         f"{', '.join(available_backends())}", file=file, key="backend")


def _parse_value(text: str):
    """A --set value: TOML syntax where possible (numbers, booleans, strings, lists)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_settings(raw: dict, settings: dict[str, str], file: str) -> dict:
    """Apply `--set KEY=VALUE`: a dotted scene key (e.g. time.dt), else a model parameter."""
    raw = copy.deepcopy(raw)
    for key, text in settings.items():
        value = _parse_value(text)
        parts = key.split(".")
        if parts[0] not in SCHEMA:
            raw.setdefault("parameters", {})[key] = value
            continue
        target = raw
        for part in parts[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise SceneError("cannot set a key inside a value", file=file, key=key)
        target[parts[-1]] = value
    return raw


def load_scene(path: str | Path, settings: dict[str, str] | None = None) -> Scene:
    """Read, override (`--set`), validate and default-fill a scene file."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as err:
        raise SceneError(f"the scene file is not UTF-8 text (byte {err.start}); save it as "
                         "UTF-8", file=str(path)) from None
    except OSError as err:
        raise SceneError(f"cannot read scene file: {err.strerror}", file=str(path)) from None
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"invalid TOML: {err}", file=str(path)) from None
    raw = _read_older_spellings(apply_settings(raw, settings or {}, str(path)), str(path))
    data = _fill(SCHEMA, raw, "", str(path))
    _check_values(data, str(path))
    if data["mesh"]["file"] is not None:
        for key in BUILTIN_ONLY:
            if key in raw.get("mesh", {}):
                via = " (set by --resolution)" if key == "resolution" and settings and \
                    "mesh.resolution" in settings else ""
                raise SceneError(f"applies to built-in meshes only{via}; a file mesh "
                                 "(mesh.file) is used as it is: remove the key, or refine the "
                                 "mesh in the program that made it", file=str(path),
                                 key=f"mesh.{key}")
    _check_backend(data["backend"], str(path))
    scene = Scene(path, data)
    if not scene.model_path.is_file():
        raise SceneError(f"model file not found: {scene.model_path}", file=str(path), key="model")
    return scene
