"""The Newton stopping rule is tied to what is reported: stopping at an error estimate of 1e-9
of ‖u‖ (the default) instead of 1e-11 changes no summary column of a two-way run by more than
1e-6 of that column's scale (graft case 2, where the feedback through the stress amplifies
the mechanics error among the paper's cases)."""

import csv
from dataclasses import replace

import numpy as np
import pytest

from netdsl.mechanics import solver
from netdsl.cli.main import main


def _summary(folder):
    with open(folder / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _change_against_a_tight_stop(tmp_path, monkeypatch, args) -> float:
    """Largest change of a summary column (relative to its scale) between a run with the
    plan's Newton stop and one stopping at 1e-11 of ‖u‖."""
    assert main([*args, "--out", str(tmp_path / "default")]) == 0
    newton = solver.newton
    monkeypatch.setattr(solver, "newton", lambda s, o: newton(s, replace(o, itol=1e-11)))
    assert main([*args, "--out", str(tmp_path / "tight")]) == 0
    monkeypatch.undo()
    default, tight = _summary(tmp_path / "default"), _summary(tmp_path / "tight")
    return max(np.abs(default[k] - tight[k]).max() / np.abs(tight[k]).max()
               for k in tight if k != "t" and np.abs(tight[k]).max() > 0)


def test_the_default_newton_stop_leaves_the_reported_numbers_unchanged(tmp_path, monkeypatch):
    args = ["simulate", "models/graft_case2.toml", "--resolution", "coarse", "--set",
            "time.end=4", "--set", "time.output_every=1"]
    assert 0 < _change_against_a_tight_stop(tmp_path, monkeypatch, args) < 1e-6


def test_with_error_control_the_newton_stop_adds_nothing_to_the_time_error(tmp_path,
                                                                          monkeypatch):
    """With time.rtol > 0 Newton stops at an error estimate of 1e-2·rtol of ‖u‖ (the plan's
    choice). On the two-way graft case 4 (the stress switch, the step sizes following the
    mechanics) the run's error against a time.rtol = 1e-6 run is no larger than with a 1e-11
    stop (measured 8.7e-4 against 9.2e-4 of a column's scale, the time error of rtol 1e-3)."""
    from netdsl.scene.plan import make_plan
    from netdsl.scene.schema import load_scene

    scene = load_scene("models/graft_case4.toml", {"time.scheme": "trbdf2", "time.rtol": "1e-3"})
    assert make_plan(scene).mechanics.newton_itol == pytest.approx(1e-5)
    assert make_plan(load_scene("models/graft_case4.toml")).mechanics.newton_itol == 1e-9
    args = ["simulate", "models/graft_case4.toml", "--resolution", "coarse", "--set",
            "time.end=3", "--set", "time.output_every=1"]
    assert main([*args, "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-6", "--out", str(tmp_path / "reference")]) == 0
    _change_against_a_tight_stop(tmp_path, monkeypatch, [*args, "--set", "time.scheme=trbdf2", "--set", "time.rtol=1e-3"])
    reference = _summary(tmp_path / "reference")

    def error(name):
        run = _summary(tmp_path / name)
        return max(np.abs(run[k] - reference[k]).max() / np.abs(reference[k]).max()
                   for k in reference if k != "t" and np.abs(reference[k]).max() > 0)

    assert 2e-4 < error("tight") < 2e-3
    assert error("default") <= 1.25 * error("tight")
