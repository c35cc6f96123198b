"""The files of a fit (``netdsl fit --out DIR``, docs/guide/calibration.md).

- ``parameters.tsv``: per estimated parameter its id, scale, the estimate on that scale, the
  linear value, the interval (lower, upper; linear) and the interval's method;
- ``starts.tsv``: per start (best first) its index (0: the nominal point), final objective
  value, objective evaluations, wall time (s), status and the optimiser's exit message;
- ``waterfall.png``: the final values of the starts, ascending;
- ``fit_<observableId>.png``: data and fitted simulations against time, per condition;
- ``profiles.png`` (profiles only): each parameter's likelihood ratio with the threshold;
- ``result.yaml``: llh, chi2, fval, the parameters, starts, evaluations, wall time, optimiser
  and seed (written last: its presence says the other files are complete).

Everything is written into ``DIR/.fit.partial`` first, then moved into place file by file,
replacing an earlier fit's files (and removing those the new fit does not write), so no
half-written file appears under its name and a failed fit leaves nothing that blocks its
rerun.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np

#: files of an earlier fit that a new one replaces or removes
FIT_FILES = ("parameters.tsv", "starts.tsv", "waterfall.png", "profiles.png", "result.yaml")
PARTIAL = ".fit.partial"


def prepare_out(out: str | Path) -> Path:
    """The checked output folder (created): not another command's results folder."""
    from netdsl.output.writers import check_foreign, prepare_folder

    folder = Path(out)
    check_foreign(folder, "fit")
    return prepare_folder(folder)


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
    """Replace the earlier fit's files in folder by those in partial (result.yaml last)."""
    new = sorted(partial.iterdir(), key=lambda p: p.name == "result.yaml")
    names = {p.name for p in new}
    for old in [*(folder / n for n in FIT_FILES), *folder.glob("fit_*.png")]:
        if old.name not in names and old.is_file():
            old.unlink()
    moved = []
    for path in new:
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
    _tsv(path, ["parameterId", "parameterScale", "estimate", "value", "lower", "upper",
                "method"], rows)


def write_starts(path: Path, fitted) -> None:
    rows = [[s["start"], s["fval"], s["evaluations"], s["wall_s"],
             "ok" if s["ok"] else "failed", s["message"]]
            for s in fitted.starts]
    _tsv(path, ["start", "fval", "evaluations", "wall_s", "status", "message"], rows)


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
    (lines) against time, one colour per condition."""
    from netdsl.output.plots import _figure, save

    plt = _figure()
    for observable, rows in table.groupby("observableId", sort=True):
        fig, ax = plt.subplots(figsize=(6.0, 4.0))
        for k, (condition, sub) in enumerate(rows.groupby("simulationConditionId", sort=True)):
            sub = sub.sort_values("time")
            color = f"C{k % 10}"
            if "measurement" in sub:
                ax.plot(sub["time"], sub["measurement"], "o", color=color, ms=4)
            line = sub.groupby("time")["simulation"].first()      # replicates: once
            ax.plot(line.index, line.values, "-", color=color, label=str(condition))
        ax.set_xlabel("time")
        ax.set_ylabel(str(observable))
        ax.set_title(f"{observable}: data (dots) and fit (lines)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, title="condition", title_fontsize=7)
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
