"""Reading a run folder written by `netdsl simulate SCENE.toml` (the one reader of the format;
``netdsl.read_run`` is ``read_run`` here).

A run folder holds ``fields.xdmf`` + ``fields.h5`` (vertex fields per output time, see
:class:`netdsl.output.writers.TimeSeriesWriter`), ``summary.csv`` (one row per output time),
``run.json`` (timings, Newton iterations) and, for tubes, ``thickness_vs_z.csv``.
"""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field as dataclass_field
from pathlib import Path

import numpy as np

from netdsl.errors import NetdslError, finite_number


class RunFolderError(NetdslError):
    """A run folder (or one of its files) that cannot be read."""


@dataclass(eq=False)
class Run:
    """A run folder: ``points`` [nv, 3] (mm), ``tets`` [ne, 4], ``times`` [nt] (year), per
    output time the vertex fields it holds (``steps``: {name: HDF5 dataset path}, ``kinds``:
    {name: "Scalar" | "Vector"}); ``fields`` (names), ``field(name, time=...)`` one vertex field
    [nv] or [nv, 3], ``summary`` {column: [nt]} (summary.csv), ``report`` (run.json: timings,
    Newton iterations, mesh size, coupling). ``netdsl.read_run`` returns it."""

    path: Path
    h5_path: Path
    points: np.ndarray
    tets: np.ndarray
    times: np.ndarray
    steps: list[dict[str, str]]
    kinds: dict[str, str]
    _summary: dict | None = dataclass_field(default=None, repr=False)
    _report: dict | None = dataclass_field(default=None, repr=False)

    def __repr__(self) -> str:
        return (f"<netdsl.Run {str(self.path)!r}: {len(self.points)} vertices, "
                f"{len(self.times)} output times>")

    def read(self, step: int, name: str) -> np.ndarray:
        """Field ``name`` at output ``step``: [nv] or [nv,3]."""
        import h5py

        try:
            with h5py.File(self.h5_path, "r", locking=False) as f:
                return np.asarray(f[self.steps[step][name]], dtype=np.float64)
        except (OSError, KeyError) as err:
            raise RunFolderError(f"{self.h5_path}: cannot read {name!r} at t = "
                               f"{self.times[step]:g}: {err}") from None

    @property
    def folder(self) -> Path:
        """The run folder (``path`` itself, or the folder of the ``.xdmf`` file read)."""
        return self.path if self.path.suffix != ".xdmf" else self.path.parent

    @property
    def fields(self) -> tuple[str, ...]:
        """The names of the vertex fields of any output time, in the order written."""
        names: dict[str, None] = {}
        for step in self.steps:
            names.update(dict.fromkeys(step))
        return tuple(names)

    @property
    def summary(self) -> dict[str, np.ndarray]:
        """summary.csv as {column: values [nt]} (a copy; read once)."""
        if self._summary is None:
            self._summary = read_summary(self.folder)
        return {k: v.copy() for k, v in self._summary.items()}

    @property
    def report(self) -> dict:
        """run.json (a copy; read once)."""
        if self._report is None:
            self._report = read_report(self.folder)
        return json.loads(json.dumps(self._report))

    def step_of(self, time: float) -> int:
        """Index of the output time equal to ``time`` (year, to 1e-9 relative); else an error
        listing the output times."""
        t = finite_number(time, "time")
        hits = np.flatnonzero(np.abs(self.times - t) <= 1e-9 * max(1.0, abs(t)))
        if hits.size == 0:
            raise RunFolderError(f"{self.path}: no output at t = {t:g} (output times: "
                                 f"{', '.join(f'{x:g}' for x in self.times)})")
        return int(hits[0])

    def field(self, name: str, time: float | None = None, *, step: int | None = None
              ) -> np.ndarray:
        """Vertex field ``name`` at output ``time`` (year) or index ``step`` (default: the
        last output): [nv] for scalars, [nv, 3] for vectors such as ``u``."""
        if time is not None and step is not None:
            raise NetdslError("field: give time or step, not both")
        if step is None:
            step = len(self.times) - 1 if time is None else self.step_of(time)
        elif not -len(self.times) <= step < len(self.times):
            raise RunFolderError(f"{self.path}: step {step} out of range "
                                 f"({len(self.times)} output times)")
        step = step % len(self.times)
        if name not in self.fields:
            raise RunFolderError(f"{self.path}: no field named {name!r} (fields: "
                                 f"{', '.join(self.fields)})")
        if name not in self.steps[step]:
            raise RunFolderError(f"{self.path}: no field {name!r} at t = "
                                 f"{self.times[step]:g}")
        return self.read(step, name)




def read_run(path: str | Path) -> Run:
    """Read a run folder (or its ``.xdmf`` file) written by TimeSeriesWriter."""
    path = Path(path)
    xdmf = path if path.suffix == ".xdmf" else path / "fields.xdmf"
    if not path.exists():
        raise RunFolderError(f"{path}: no such run folder")
    if not xdmf.is_file():
        raise RunFolderError(f"{path}: no fields.xdmf (not a netdsl scene output folder?)")
    try:
        grids = [g for g in ET.parse(xdmf).iter("Grid") if g.get("GridType") == "Uniform"]
    except ET.ParseError as err:
        raise RunFolderError(f"{xdmf}: not readable XDMF: {err}") from None
    if not grids:
        raise RunFolderError(f"{xdmf}: no output times")

    def dataset(item) -> tuple[str, str]:
        h5name, _, name = (item.text or "").strip().partition(":")
        return h5name, name

    try:
        h5name, geometry = dataset(grids[0].find("Geometry/DataItem"))
        _, topology = dataset(grids[0].find("Topology/DataItem"))
        times = np.array([float(g.find("Time").get("Value")) for g in grids])
        steps, kinds = [], {}
        for g in grids:
            steps.append({})
            for a in g.iter("Attribute"):
                steps[-1][a.get("Name")] = dataset(a.find("DataItem"))[1]
                kinds[a.get("Name")] = a.get("AttributeType")
    except (AttributeError, TypeError, ValueError) as err:
        raise RunFolderError(f"{xdmf}: unexpected XDMF layout ({err})") from None
    h5_path = xdmf.parent / h5name
    import h5py

    try:
        with h5py.File(h5_path, "r", locking=False) as f:
            points = np.asarray(f[geometry], dtype=np.float64)
            tets = np.asarray(f[topology], dtype=np.int64)
    except (OSError, KeyError) as err:
        raise RunFolderError(f"{h5_path}: cannot read the mesh: {err}") from None
    return Run(path, h5_path, points, tets, times, steps, kinds)


def read_summary(path: str | Path) -> dict[str, np.ndarray]:
    """``summary.csv`` of a run folder (or the file itself) as {column: values [nt]}."""
    path = Path(path)
    if path.is_dir():
        path = path / "summary.csv"
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as err:
        raise RunFolderError(f"{path}: cannot read: {err.strerror}") from None
    if not rows:
        raise RunFolderError(f"{path}: no output times")
    try:
        return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    except (TypeError, ValueError) as err:
        raise RunFolderError(f"{path}: not a netdsl summary ({err})") from None


def read_report(folder: str | Path) -> dict:
    """``run.json`` of a run folder: timings (s), Newton iterations, mesh size, coupling."""
    path = Path(folder) / "run.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise RunFolderError(f"{path}: cannot read: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise RunFolderError(f"{path}: not JSON: {err}") from None
