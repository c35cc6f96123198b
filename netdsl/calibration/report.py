"""The files of a fit (``netdsl fit --out DIR``, docs/guide/calibration.md).

- ``parameters.tsv``: per estimated parameter its id, scale, the estimate on that scale, the
  linear value, the interval (lower, upper; linear) and the interval's method;
- ``starts.tsv``: per start (best first) its index (0: the nominal point), final objective
  value, objective evaluations, wall time (s), status and the optimiser's exit message;
- ``waterfall.png``: the final values of the starts, ascending;
- ``fit_<observableId>.png``: data and fitted simulations against time, per condition (or
  against the conditions, for one time per condition);
- ``profiles.png`` (profiles only): each parameter's likelihood ratio with the threshold;
- ``result.yaml``: llh, chi2, fval, the parameters, starts, evaluations, wall time, optimiser
  and seed (written last: its presence says the other files are complete).

The folder follows the rule of every command that writes one
(``netdsl.output.writers.claim_folder``): an earlier complete fit there (its result.yaml) is
refused unless ``overwrite``, then removed first; what an unfinished fit left is removed. A file
of one of these names that a fit did not write (a PEtab parameter table ``parameters.tsv``) is
never replaced: the folder is refused. Everything is written into ``DIR/.fit.partial`` first,
then moved into place file by file, result.yaml last, so no half-written file appears under its
name.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np

#: the files of a fit (and its fit_<observableId>.png)
FIT_FILES = ("parameters.tsv", "starts.tsv", "waterfall.png", "profiles.png", "result.yaml")
PARTIAL = ".fit.partial"


#: the first line of a fit's tables: a file of that name with another header is not a fit's
HEADERS = {"parameters.tsv": "parameterId\tparameterScale\testimate\tvalue\tlower\tupper\t"
                             "method",
           "starts.tsv": "start\tfval\tevaluations\twall_s\tstatus\tmessage"}


def prepare_out(out: str | Path, overwrite: bool = False) -> Path:
    """The output folder, checked (`check_out`) and created, an earlier fit's files removed."""
    return _claim(out, overwrite, create=True)


def check_out(out: str | Path, overwrite: bool = False) -> Path:
    """The output folder if a fit may write there (nothing on disk changes): not another
    command's results folder; no earlier complete fit (its result.yaml) unless ``overwrite``;
    and no file a fit would replace that is not an earlier fit's (a PEtab parameter table
    named parameters.tsv, a result.yaml of ``netdsl simulate``). A PathError otherwise."""
    return _claim(out, overwrite, create=False)


def _claim(out, overwrite: bool, create: bool) -> Path:
    from netdsl.errors import PathError
    from netdsl.output.writers import check_foreign, claim_folder

    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise PathError(folder, "exists and is not a folder",
                        hint="give a folder name for the outputs")
    check_foreign(folder, "fit")
    for name in FIT_FILES:
        if (folder / name).is_file() and not _from_a_fit(folder / name):
            raise PathError(folder / name, "it is not a file of an earlier fit",
                            what="refusing to replace",
                            hint="choose another --out (a fit writes parameters.tsv, "
                                 "starts.tsv, result.yaml and plots there)")
    earlier = [p for p in [*(folder / n for n in FIT_FILES), *folder.glob("fit_*.png"),
                           folder / PARTIAL] if p.exists()]
    return claim_folder(folder, "fit", earlier, blocks=(folder / "result.yaml").is_file(),
                        overwrite=overwrite, create=create)


def _from_a_fit(path: Path) -> bool:
    """Whether the file at path was written by a fit (tables by their header, result.yaml by
    its keys; plots by their names)."""
    if path.name in HEADERS:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.readline().rstrip("\n") == HEADERS[path.name]
    if path.name == "result.yaml":
        import yaml

        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError):
            return False
        return isinstance(data, dict) and {"optimizer", "interval_method"} <= set(data)
    return True


def write_fit(folder: Path, fitted, objective) -> list[Path]:
    """Write every file of the fit into folder; returns their paths."""
    partial = folder / PARTIAL
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    try:
        write_parameters(partial / "parameters.tsv", fitted)
        write_starts(partial / "starts.tsv", fitted)
        plot_waterfall(partial / "waterfall.png", fitted)
        table = _simulation_table(objective, fitted.x)
        if table is not None:
            plot_observables(partial, table)
        if fitted.profiles:
            plot_profiles(partial / "profiles.png", fitted)
        write_result(partial / "result.yaml", fitted)
        return _move_into(partial, folder)
    finally:
        shutil.rmtree(partial, ignore_errors=True)


def _move_into(partial: Path, folder: Path) -> list[Path]:
    """Move the files from partial into folder, result.yaml last."""
    moved = []
    for path in sorted(partial.iterdir(), key=lambda p: p.name == "result.yaml"):
        os.replace(path, folder / path.name)
        moved.append(folder / path.name)
    return moved


def _simulation_table(objective, x):
    """The objective's simulation table at x, or None when it gives none."""
    try:
        return objective.simulation_table(x)
    except NotImplementedError:
        return None


# ----------------------------------------------------------------------------- tables

def _tsv(path: Path, header: list[str], rows: list[list]) -> None:
    """A tab-separated table: numbers by repr, None and NaN empty."""
    from netdsl.output.writers import atomic_write_text

    lines = ["\t".join(header)] + ["\t".join(map(_cell, row)) for row in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return " ".join(str(value).split())


def write_parameters(path: Path, fitted) -> None:
    rows = []
    for name, scale, x, v in zip(fitted.names, fitted.scales, fitted.x, fitted.linear):
        low, high = fitted.intervals.get(name, (None, None))
        rows.append([name, scale, float(x), float(v), low, high, fitted.interval_method])
    _tsv(path, HEADERS["parameters.tsv"].split("\t"), rows)


def write_starts(path: Path, fitted) -> None:
    rows = [[s["start"], s["fval"], s["evaluations"], s["wall_s"],
             "ok" if s["ok"] else "failed", s["message"]]
            for s in fitted.starts]
    _tsv(path, HEADERS["starts.tsv"].split("\t"), rows)


def result_dict(fitted) -> dict:
    """The content of result.yaml (plain numbers and strings)."""
    params = {}
    for name, scale, x, v in zip(fitted.names, fitted.scales, fitted.x, fitted.linear):
        entry = {"scale": scale, "estimate": float(x), "value": float(v)}
        if name in fitted.intervals:
            entry["lower"], entry["upper"] = map(float, fitted.intervals[name])
        params[name] = entry
    failed = sum(not s["ok"] for s in fitted.starts)
    return {"fval": float(fitted.fval), "llh": float(fitted.llh), "chi2": float(fitted.chi2),
            "parameters": params, "interval_method": fitted.interval_method,
            "confidence": float(fitted.confidence),
            "starts": {"total": len(fitted.starts), "failed": failed},
            "fevals": int(fitted.fevals), "wall_s": float(fitted.wall_s),
            "optimizer": fitted.optimizer, "seed": int(fitted.seed)}


def write_result(path: Path, fitted) -> None:
    import yaml

    from netdsl.output.writers import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(result_dict(fitted), sort_keys=False))


# ----------------------------------------------------------------------------- plots

def plot_waterfall(path: Path, fitted) -> None:
    """Final values minus the best + 1 (log axis), ascending; failed starts marked on top."""
    from netdsl.output.plots import _figure, save

    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    fvals = np.asarray(fitted.fvals, float)
    ok = np.isfinite(fvals)
    index = np.arange(1, len(fvals) + 1)
    ax.semilogy(index[ok], fvals[ok] - fvals[ok].min() + 1.0, "o-", ms=4)
    if (~ok).any():
        top = (fvals[ok] - fvals[ok].min() + 1.0).max() * 2.0
        ax.semilogy(index[~ok], np.full((~ok).sum(), top), "rx", label="failed")
        ax.legend()
    ax.set_xlabel("start, ordered by final value")
    ax.set_ylabel("objective - best + 1")
    ax.set_title(f"{len(fvals)} starts ({fitted.optimizer}), best {fvals[ok].min():.6g}")
    ax.grid(alpha=0.3)
    save(fig, path)


def plot_observables(folder: Path, table) -> None:
    """fit_<observableId>.png: measurements (dots, when the table has them) and simulations
    (lines with crosses) against time, one colour per condition; an observable measured at
    one time per condition (a dose response) against the conditions instead."""
    from netdsl.output.plots import _figure, save

    plt = _figure()
    for observable, rows in table.groupby("observableId", sort=True):
        fig, ax = plt.subplots(figsize=(6.0, 4.0))
        groups = list(rows.groupby("simulationConditionId", sort=True))
        by_condition = all(sub["time"].nunique() == 1 for _, sub in groups) and len(groups) > 1
        for k, (condition, sub) in enumerate(groups):
            x = np.full(len(sub), float(k)) if by_condition else sub["time"].to_numpy(float)
            if "measurement" in sub:
                ax.plot(x, sub["measurement"], "o", color=f"C{k % 10}", ms=4)
            line = sub.assign(x=x).groupby("x")["simulation"].first()     # replicates: once
            ax.plot(line.index, line.values, "-x", color=f"C{k % 10}", ms=5,
                    label=str(condition))
        if by_condition:
            ax.set_xticks(range(len(groups)), [str(c) for c, _ in groups], rotation=45,
                          fontsize=7)
            ax.set_xlabel(f"condition (time {groups[0][1]['time'].iloc[0]:g})")
        else:
            ax.set_xlabel("time")
            ax.legend(fontsize=7, title="condition", title_fontsize=7)
        ax.set_ylabel(str(observable))
        ax.set_title(f"{observable}: data (dots) and fit (crosses)" if "measurement" in rows
                     else f"{observable}: fit (no measurements in the simulation table)")
        ax.grid(alpha=0.3)
        save(fig, folder / f"fit_{_file_safe(str(observable))}.png")


def _file_safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def plot_profiles(path: Path, fitted) -> None:
    """Each parameter's likelihood ratio on its scale, the 95 % threshold, the estimate."""
    from pypesto.profile import chi2_quantile_to_ratio

    from netdsl.output.plots import _figure, save

    plt = _figure()
    names = list(fitted.profiles)
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.4), squeeze=False)
    threshold = chi2_quantile_to_ratio(fitted.confidence)
    for ax, name in zip(axes[0], names):
        xs, ratios = fitted.profiles[name]
        order = np.argsort(xs)
        ax.plot(xs[order], ratios[order], "-", marker=".", ms=3)
        ax.axhline(threshold, color="k", ls="--", lw=0.8)
        ax.axvline(fitted.x[fitted.names.index(name)], color="C3", lw=0.8)
        scale = fitted.scales[fitted.names.index(name)]
        ax.set_xlabel(name if scale == "lin" else f"{scale}({name})")
        ax.set_ylim(0.0, 1.05)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("likelihood ratio")
    fig.suptitle(f"profile likelihoods; dashed: {fitted.confidence:.0%} threshold")
    fig.tight_layout()
    save(fig, path)
