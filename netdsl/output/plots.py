"""PNG plots people look at instead of numbers (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from netdsl.output.writers import atomic_write


def _figure():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, target: str | Path) -> None:
    """Save a figure as PNG atomically (a partly written PNG never appears under its name)."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        atomic_write(target, lambda f: fig.savefig(f, format="png", dpi=120,
                                                   bbox_inches="tight"), mode="wb")
    finally:
        _figure().close(fig)


def plot_lines(target: str | Path, x: np.ndarray, curves: dict[str, np.ndarray], xlabel: str,
               ylabel: str, title: str, bands: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
    """One line per curve against x; optional shaded (low, high) bands, e.g. min/max over a mesh."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, y in curves.items():
        line, = ax.plot(x, y, label=name)
        if bands and name in bands:
            low, high = bands[name]
            ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    save(fig, target)


def plot_run(folder: str | Path, history: dict[str, np.ndarray], species: list[str]) -> None:
    """Species extremes vs time (paper Fig. 7) and growth extremes vs time; for a run of
    mechanics alone (no theta columns) the largest displacement and J against the load.

    ``history`` is the summary as {column: values [nt]} (`netdsl.output.reader.read_summary`).
    """
    folder = Path(folder)
    t = history["t"]
    if "theta_max" not in history:
        plot_lines(folder / "load_path.png", t,
                   {"u_max (mm)": history["u_max"], "J_max": history["J_max"],
                    "J_min": history["J_min"]}, "load fraction", "", "mechanics over the load")
        return
    curves = {s: history[f"{s}_mean"] for s in species}
    bands = {s: (history[f"{s}_min"], history[f"{s}_max"]) for s in species}
    plot_lines(folder / "species_vs_time.png", t, curves, "t (year)",
               "concentration (mean, band: min-max)", "species over time", bands)
    plot_lines(folder / "growth_vs_time.png", t,
               {"theta_max": history["theta_max"], "J_max": history["J_max"]}, "t (year)", "",
               "growth over time")
