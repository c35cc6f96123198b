"""The Python API: models, well-mixed runs, steady states, scenes and run folders as plain data.

    import netdsl
    model = netdsl.load_model("models/aneurysm.net")        # or .net text (a str with a newline)
    run = model.simulate(t_end=10, dt=0.1, inputs={"TGFb": 0.5})
    run["MMP"]                                               # numpy array over run.t
    eq = model.equilibrium("TGFb", np.linspace(0, 1, 101))
    eq["MMP"], eq.stable, eq.sensitivity_of("MMP")
    result = netdsl.run_scene("models/graft_case1.toml", "out", resolution="coarse",
                              settings={"time.end": 1.0})
    result.summary["theta_max"], result.field("theta", time=1.0)
    netdsl.read_run("out")                                   # the same Run, from the folder
    fitted = netdsl.fit("problem.yaml", starts=10, out="fit")  # a PEtab problem or a scene
    fitted.linear, fitted.intervals                          # calibration (FitResult)

Values go in as Python numbers (and strings, lists, booleans for scene keys); results come out
as numpy arrays, dicts and tuples of names. Every failure is a :class:`netdsl.errors.NetdslError`
(ModelError for model names and values, SceneError for scene keys, RunFolderError for run
folders). This module calls the same layers as the command line (``netdsl.formats``,
``netdsl.codegen``, ``netdsl.chemistry``, ``netdsl.scene``, ``netdsl.driver``,
``netdsl.output.reader``), so its numbers are the CLI's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from netdsl.errors import ModelError, NetdslError, SceneError, finite_number
from netdsl.scene.scene import Scene as SceneBase

__all__ = ["Model", "Trajectory", "Equilibrium", "Scene", "Run", "load_model", "load_scene",
           "run_scene", "read_run", "load_objective", "fit", "FitResult"]

# reserved inputs a well-mixed run or a sweep can set (netdsl.network.odesystem.RESERVED)
_RESERVED = ("X", "Y", "Z", "t", "tr_sigma", "J", "theta")




# ----- models -------------------------------------------------------------------------------
class Model:
    """A reaction network loaded from a file or text (wraps :class:`netdsl.network.Network`).

    ``species`` are the solved species (the columns of every result), ``inputs`` the prescribed
    species (reserved inputs X, Y, Z, t, tr_sigma, J, theta can be set as well),
    ``parameters`` the tunable parameters with their default values, ``derived_parameters``
    the parameters defined by an expression (overriding one turns it into a number).
    """

    def __init__(self, network):
        self.network = network
        self._compiled: dict[tuple, Any] = {}

    def __repr__(self) -> str:
        return (f"<netdsl.Model {self.name!r}: species {', '.join(self.species)}; "
                f"parameters {', '.join(self.network.params) or 'none'}>")

    @property
    def name(self) -> str:
        return self.network.name

    @property
    def file(self) -> str | None:
        return self.network.file

    @property
    def species(self) -> tuple[str, ...]:
        return tuple(self.network.solved_species)

    @property
    def inputs(self) -> tuple[str, ...]:
        return tuple(self.network.prescribed_species)

    @property
    def parameters(self) -> dict[str, float]:
        return self.network.tunable_parameters()

    @property
    def derived_parameters(self) -> dict[str, str]:
        tunable = self.parameters
        return {k: str(v) for k, v in self.network.params.items() if k not in tunable}

    # overrides ------------------------------------------------------------------------------
    def _where(self) -> str:
        return self.file or self.name

    def _split(self, params: Mapping | None, inputs: Mapping | None) -> tuple[dict, dict]:
        """Checked (parameter values, input values) through Network.split_assignments."""
        params, inputs = dict(params or {}), dict(inputs or {})
        known_inputs = list(self.inputs) + list(_RESERVED)
        for name in params:
            if name not in self.network.params:
                from netdsl.network.semantics import suggestion
                close = suggestion(name, self.network.params)
                raise ModelError(f"no parameter named {name!r} in the model", file=self._where(),
                                 hint=(f"{close} " if close else "") + "parameters: "
                                 + (", ".join(self.network.params) or "none"))
        for name in inputs:
            if name not in known_inputs:
                extra = " (it is a parameter: pass it in params=)" \
                    if name in self.network.params else ""
                raise ModelError(f"no input named {name!r} in the model{extra}",
                                 file=self._where(), hint="inputs: " + ", ".join(known_inputs))
        text = {k: repr(finite_number(v, f"params[{k!r}]")) for k, v in params.items()}
        text.update({k: repr(finite_number(v, f"inputs[{k!r}]")) for k, v in inputs.items()})
        return self.network.split_assignments(text)

    def _system(self, params: dict, fixed: Iterable[str]):
        """(OdeSystem, CompiledSystem) for these parameter values and fixed inputs (cached)."""
        fixed = sorted(set(fixed) & set(self.inputs))
        key = (tuple(sorted(params.items())), tuple(fixed))
        if key not in self._compiled:
            from netdsl.codegen import compile_system
            system = self.network.to_ode_system(params).with_fixed_inputs(set(fixed))
            self._compiled[key] = (system, compile_system(system))
        return self._compiled[key]

    def compile(self, params: Mapping | None = None, *, fixed_inputs: Iterable[str] = (),
                **overrides):
        """The compiled kernels (:class:`netdsl.codegen.CompiledSystem`: ``.rates(c, fields,
        p)``, ``.jacobian(...)``, ``.state_names``, ``.input_names``, ``.param_names``,
        ``.p_default``) at these parameter values (``params`` dict or keywords), with the
        prescribed species named in ``fixed_inputs`` held as plain input columns (their
        formula not evaluated), as :meth:`simulate` does for the inputs it is given."""
        if isinstance(fixed_inputs, str):
            fixed_inputs = [fixed_inputs]
        names = list(fixed_inputs)
        p, _ = self._split({**dict(params or {}), **overrides}, {n: 0.0 for n in names})
        return self._system(p, names)[1]

    # well-mixed -----------------------------------------------------------------------------
    def simulate(self, t_end: float, dt: float, *, inputs: Mapping | None = None,
                 params: Mapping | None = None, initial: Mapping | None = None,
                 rtol: float = 1e-8, atol: float | None = None) -> "Trajectory":
        """Integrate the well-mixed network (one point) to t = 0, dt, ..., t_end (year).

        ``inputs`` holds prescribed species (held at that value) and reserved inputs (X, Y, Z,
        tr_sigma, J, theta; unset ones are 0, J and theta 1), ``params`` parameter overrides,
        ``initial`` initial values of solved species (default: the model's ``init``).
        ``atol`` defaults to ``rtol * 1e-3`` (as ``netdsl simulate MODEL.net``).
        """
        from netdsl.chemistry.wellmixed import simulate_well_mixed

        t_end, dt = finite_number(t_end, "t_end"), finite_number(dt, "dt")
        if not (t_end > 0 and dt > 0):
            raise NetdslError(f"t_end and dt must be positive (got t_end = {t_end:g}, "
                              f"dt = {dt:g})")
        rtol = finite_number(rtol, "rtol")
        atol = rtol * 1e-3 if atol is None else finite_number(atol, "atol")
        p, x = self._split(params, inputs)
        system, compiled = self._system(p, x)
        names = tuple(s.name for s in system.states)
        c0 = np.array(system.initial or np.zeros(len(names)), dtype=np.float64)
        for name, value in dict(initial or {}).items():
            if name not in names:
                raise ModelError(f"initial: no solved species named {name!r}",
                                 file=self._where(), hint="species: " + ", ".join(names))
            c0[names.index(name)] = finite_number(value, f"initial[{name!r}]")
        t, c = simulate_well_mixed(compiled, c0, system.input_row(x),
                                   np.array(system.param_values), t_end, dt, rtol=rtol,
                                   atol=atol)
        return _with_derived_columns(self.network, system, Trajectory(t, c, names),
                                     system.input_row(x))

    # steady states --------------------------------------------------------------------------
    def equilibrium(self, input: str, values, *, params: Mapping | None = None,
                    inputs: Mapping | None = None, guess: Mapping | None = None
                    ) -> "Equilibrium":
        """Steady states along ``input`` (a prescribed species or a parameter) at ``values``
        (a number or a sequence), by Newton with continuation; with stability (Jacobian
        eigenvalues) and the sensitivity d(species)/d(input). ``params`` and ``inputs`` fix
        the others (as for :meth:`simulate`); ``guess`` starts Newton at the first value."""
        from netdsl.chemistry.equilibrium import sweep

        values = np.atleast_1d(np.asarray(values, dtype=np.float64)).reshape(-1)
        if values.size == 0 or not np.all(np.isfinite(values)):
            raise NetdslError(f"equilibrium({input!r}): values must be finite numbers "
                              "(at least one)")
        p, x = self._split(params, inputs)
        if input in x or input in p:
            raise NetdslError(f"equilibrium: {input!r} is swept; do not also fix it in "
                              "params= or inputs=")
        fixed = {**x, input: 0.0} if input in self.inputs else x
        if input in self.derived_parameters:      # swept, so a number (as an override makes it)
            p = {**p, input: float(values[0])}
        system, compiled = self._system(p, fixed)
        known = [s.name for s in system.inputs] + [s.name for s in system.params]
        if input not in known:
            raise ModelError(f"equilibrium: {input!r} is not an input or parameter of the "
                             "model", file=self._where(), hint="known: " + ", ".join(known))
        c_guess = None
        names = tuple(s.name for s in system.states)
        if guess is not None:
            c_guess = np.array(system.initial or np.zeros(len(names)), dtype=np.float64)
            for name, value in dict(guess).items():
                if name not in names:
                    raise ModelError(f"guess: no solved species named {name!r}",
                                     file=self._where(), hint="species: " + ", ".join(names))
                c_guess[names.index(name)] = finite_number(value, f"guess[{name!r}]")
        result = sweep(compiled, input, values, system.input_row(x),
                       np.array(system.param_values), c_guess=c_guess)
        return Equilibrium(input, result.values, tuple(result.state_names), result.states,
                           result.stable, result.max_real_eig, result.sensitivity)


def load_model(source, *, name: str | None = None) -> Model:
    """A model from a file (a path: ``.net``, and whatever :func:`netdsl.formats.load_model`
    reads) or from netdsl ``.net`` text (a ``str`` containing a newline)."""
    if isinstance(source, str) and "\n" in source:
        from netdsl.language.parser import parse_network
        return Model(parse_network(source, file="<string>", name=name or "network"))
    if not isinstance(source, (str, Path)):
        raise NetdslError(f"load_model: expected a file path or .net text, got "
                          f"{type(source).__name__}")
    path = Path(source)
    if not path.is_file():
        raise ModelError("no such model file" if not path.exists() else "not a file",
                         file=str(path), hint="load_model reads a file path, or .net text when "
                                              "the string contains a newline")
    from netdsl.formats import load_model as load_file
    network = load_file(path)
    if name:
        network.name = name
    return Model(network)


# ----- results ------------------------------------------------------------------------------
def _column(names: tuple[str, ...], name: str, what: str) -> int:
    if name not in names:
        raise ModelError(f"{what}: no species named {name!r}", hint="species: " + ", ".join(names))
    return names.index(name)


def _with_derived_columns(network, system, run: "Trajectory", x: np.ndarray) -> "Trajectory":
    """The run (input row x [nf]) with the model's derived columns after its species
    (BioNetGen groups, SBML species set by assignment rules), as in ``netdsl simulate``'s CSV."""
    from netdsl.formats import derived_columns
    extra, values = derived_columns(network, system, run.c, run.t, x)
    if not extra:
        return run
    return Trajectory(run.t, np.hstack([run.c, values]), run.names + tuple(extra))


@dataclass(frozen=True)
class Trajectory:
    """A well-mixed run: ``t`` [nt] (year), ``c`` [nt, ns], ``names`` [ns]; ``run["MMP"]`` is
    one species over time, ``run["t"]`` the times; ``as_dict()`` gives {"t": ..., species: ...}
    (the columns of ``netdsl simulate MODEL.net``'s CSV)."""

    t: np.ndarray
    c: np.ndarray
    names: tuple[str, ...]

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        return self.c[:, _column(self.names, name, "trajectory")]

    def final(self) -> dict[str, float]:
        """The state at t_end as {species: value}."""
        return {n: float(v) for n, v in zip(self.names, self.c[-1])}

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"t": self.t, **{n: self.c[:, i] for i, n in enumerate(self.names)}}


@dataclass(frozen=True)
class Equilibrium:
    """Steady states along ``input``: ``values`` [nv], ``states`` [nv, ns] (columns ``names``),
    ``stable`` [nv] (all Jacobian eigenvalues have real part < 0), ``max_real_eig`` [nv]
    (1/year), ``sensitivity`` [nv, ns] (d state / d input). ``eq["MMP"]`` is one species,
    ``eq[input]`` the values; ``as_dict()`` has the columns of ``netdsl equilibrium``'s CSV."""

    input: str
    values: np.ndarray
    names: tuple[str, ...]
    states: np.ndarray
    stable: np.ndarray
    max_real_eig: np.ndarray
    sensitivity: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        if name == self.input:
            return self.values
        return self.states[:, _column(self.names, name, "equilibrium")]

    def sensitivity_of(self, name: str) -> np.ndarray:
        """d name / d input along the sweep [nv]."""
        return self.sensitivity[:, _column(self.names, name, "equilibrium")]

    def as_dict(self) -> dict[str, np.ndarray]:
        out = {self.input: self.values}
        out.update({n: self.states[:, i] for i, n in enumerate(self.names)})
        out.update({f"d{n}/d{self.input}": self.sensitivity[:, i]
                    for i, n in enumerate(self.names)})
        out["stable"] = self.stable
        return out


# ----- scenes -------------------------------------------------------------------------------
def _settings(settings: Mapping | None, resolution=None, backend=None,
              overrides: Mapping | None = None) -> dict[str, str]:
    """Scene settings (dotted key -> TOML text) from Python values, as the CLI builds them."""
    from netdsl.scene.schema import setting_text

    merged = {**dict(settings or {}), **dict(overrides or {})}
    if resolution is not None:
        merged["mesh.resolution"] = resolution
    if backend is not None:
        merged["backend"] = backend
    text = {}
    for key, value in merged.items():
        if not isinstance(key, str) or not key:
            raise SceneError(f"setting keys are dotted scene keys or parameter names, not "
                             f"{key!r}")
        text[key] = setting_text(value, key)
    return text


class Scene(SceneBase):
    """A validated scene (:func:`netdsl.scene.schema.load_scene`) with the settings it was
    loaded with. ``scene["time.end"]`` reads a dotted key (defaults filled in), ``data`` is
    the whole scene as a dict, ``describe()`` the plan (which effects are on), ``model()``
    the scene's model."""

    def model(self) -> Model | None:
        """The scene's model (without the scene's parameter overrides); None for a scene of
        mechanics alone."""
        return None if self.model_path is None else load_model(self.model_path)

    def describe(self) -> str:
        """The plan: which effects are on (netdsl.scene.plan)."""
        from netdsl.scene.plan import make_plan
        return make_plan(self).describe()


def load_scene(path, settings: Mapping | None = None, *, resolution=None, backend=None,
               **overrides) -> Scene:
    """Load and validate a scene file with overrides: ``settings`` maps a dotted scene key
    (``"time.end"``) or a model parameter (``"Dm"``) to a Python value, as ``--set`` does;
    keywords add more (``Dm=1e-8``); ``resolution`` ("coarse", "reference", "fine" or 1..6)
    and ``backend`` set ``mesh.resolution`` and ``backend``."""
    return _load(path, _settings(settings, resolution, backend, overrides))


def _load(path, text: dict[str, str]) -> Scene:
    """The scene file with settings given as TOML texts."""
    from netdsl.scene.schema import load_scene as load

    loaded = load(path, text)
    return Scene(loaded.path, loaded.data, loaded.settings)


def run_scene(scene, out, *, settings: Mapping | None = None, resolution=None, backend=None,
              progress: bool = False, **overrides) -> "Run | None":
    """Run a scene (a :class:`Scene` or a path) into the folder ``out`` and read it back.

    Overrides as for :func:`load_scene`; given with a Scene, they are applied on top of its
    own. ``progress`` prints the progress bar to stderr. Returns the :class:`Run` (under MPI:
    on rank 0; None on the other ranks, which write no files).
    """
    from netdsl.driver import run_plan
    from netdsl.scene.plan import make_plan

    if isinstance(scene, SceneBase):
        extra = _settings(settings, resolution, backend, overrides)
        if extra:
            scene = _load(scene.path, {**scene.settings, **extra})
    else:
        scene = load_scene(scene, settings, resolution=resolution, backend=backend,
                           **overrides)
    if out is None or str(out) == "":
        raise NetdslError("run_scene: give the output folder (out)")
    plan = make_plan(scene)
    report = run_plan(plan, out, progress=progress, settings=scene.settings)
    if not report.get("root", True):
        return None
    return read_run(out)


# ----- calibration: a PEtab problem (.yaml) or a scene calibration (.toml) fitted to data

def load_objective(problem, *, workers: int | None = None, scheduler: str | None = None,
                   rtol: float | None = None, atol: float | None = None):
    """The objective (``netdsl.calibration.objective.Objective``) of a calibration problem
    file: a PEtab problem ``.yaml``/``.yml`` (``netdsl.calibration.petab``; rtol and atol,
    default 1e-8 and 1e-10, are its integrators' tolerances) or a scene calibration
    ``.toml`` (``netdsl.calibration.scene``, whose runs go to ``workers`` / ``scheduler`` and
    use the scene's own solver tolerances)."""
    path = str(problem)
    tolerances = {k: v for k, v in (("rtol", rtol), ("atol", atol)) if v is not None}
    if path.endswith((".yaml", ".yml")):
        from netdsl.calibration.petab import load_objective as load_petab
        return load_petab(path, **tolerances)
    if path.endswith(".toml") and tolerances:
        raise NetdslError(f"{path}: error: --{next(iter(tolerances))} applies to PEtab problems; a "
                          "scene calibration's runs use the scene's solver tolerances (hint: "
                          "set them in its [settings], e.g. solver.newton_rtol)")
    if path.endswith(".toml"):
        from netdsl.calibration.scene import load_objective as load_scene_objective
        return load_scene_objective(path, workers=workers, scheduler=scheduler)
    raise NetdslError(f"{path}: not a calibration problem: give a PEtab problem (.yaml or "
                      ".yml) or a scene calibration (.toml)")


def fit(problem, *, starts: int = 20, optimizer: str = "fides", seed: int = 0,
        workers: int | None = None, scheduler: str | None = None, profile: bool = False,
        out=None, overwrite: bool = True, progress: bool = False,
        rtol: float | None = None, atol: float | None = None) -> "FitResult":
    """Fit a calibration problem (a path as for :func:`load_objective`, with its rtol and
    atol, or an Objective) by multi-start local optimisation; see ``netdsl.calibration.optimize.fit`` for the options
    and docs/guide/calibration.md for the files written into ``out`` (an earlier fit's
    replaced with ``overwrite``, else refused)."""
    from netdsl.calibration.objective import Objective
    from netdsl.calibration.optimize import fit as fit_objective

    if isinstance(problem, Objective):
        if rtol is not None or atol is not None:
            raise NetdslError("rtol and atol apply to a problem file: an objective was built "
                              "with its own tolerances")
        return fit_objective(problem, starts=starts, optimizer=optimizer, seed=seed,
                             workers=workers, scheduler=scheduler, profile=profile, out=out,
                             overwrite=overwrite, progress=progress)
    with load_objective(problem, workers=workers, scheduler=scheduler, rtol=rtol,
                        atol=atol) as objective:
        return fit_objective(objective, starts=starts, optimizer=optimizer, seed=seed,
                             workers=workers, scheduler=scheduler, profile=profile, out=out,
                             overwrite=overwrite, progress=progress)


# ----- run folders: the reader's Run (points, tets, times, fields, field, summary, report)
from netdsl.output.reader import Run, read_run  # noqa: E402  (exported as they are)
from netdsl.calibration.optimize import FitResult  # noqa: E402
