"""Mechanics verification problems at coarse resolution, at the default ramp and Newton
settings (their convergence tables: benchmarks/mechanics.py -> docs/reports/mechanics.md).

The problems and closed forms are benchmarks/mechanics_cases.py."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parents[2] / "benchmarks"))
import mechanics_cases as cases  # noqa: E402

from netdsl.api import run_scene  # noqa: E402


def _probes(tmp_path: Path, text: str, name: str = "scene") -> tuple[dict, dict]:
    """Run the scene text; the probes' rows at the last output {probe: row} and run.json."""
    scene = tmp_path / f"{name}.toml"
    scene.write_text(text)
    out = tmp_path / f"{name}_out"
    run_scene(scene, out)
    with open(out / "probes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    last = max(float(r["t"]) for r in rows)
    probes = {r["probe"]: r for r in rows if float(r["t"]) == last}
    return probes, json.loads((out / "run.json").read_text())


@pytest.mark.parametrize("formulation", ["mixed", "displacement"])
def test_uniaxial_block_is_the_closed_form_on_any_mesh(tmp_path, formulation):
    """A homogeneous deformation: both formulations reproduce it to solver precision."""
    c1, K, pressure = 0.5, 500.0, 0.3
    l1, l2 = cases.uniaxial_stretches(c1, K, pressure)
    probes, _ = _probes(tmp_path, cases.uniaxial_scene([1, 2, 1], c1, K, pressure,
                                                       formulation))
    corner = probes["corner"]
    assert float(corner["ux"]) == pytest.approx(l1 - 1, abs=1e-9)
    assert float(corner["uy"]) == pytest.approx(l2 - 1, abs=1e-9)
    assert float(corner["sigma_xx"]) == pytest.approx(-pressure, abs=1e-8)
    assert float(corner["sigma_yy"]) == pytest.approx(0.0, abs=1e-8)


def test_thick_cylinder_approaches_the_incompressible_closed_form(tmp_path):
    """Plane-strain inflation at K/mu = 1e4 in the mixed formulation: the coarse tube's inner
    radius is within its discretisation error of the incompressible closed form, and the
    displacement formulation at the same K locks (a smaller radius)."""
    c1, pressure = 0.05, 0.01
    exact = cases.cylinder_inner_radius(2 * c1, pressure, 0.5, 0.65)
    mixed, _ = _probes(tmp_path, cases.cylinder_scene("coarse", c1, 1e4 * 2 * c1, pressure),
                       "mixed")
    locked, _ = _probes(tmp_path, cases.cylinder_scene("coarse", c1, 1e4 * 2 * c1, pressure,
                                                       "displacement"), "displacement")
    a_mixed = 0.5 + float(mixed["inner"]["ux"])
    a_locked = 0.5 + float(locked["inner"]["ux"])
    assert abs(a_mixed - exact) < 2e-3 * exact
    assert a_locked < a_mixed - 5 * abs(a_mixed - exact)


def test_land_cantilever_converges_at_default_settings(tmp_path):
    """The beam of the issue: default ramp and Newton settings, P2, 10x1x1 hexes; the mixed
    tip deflection does not drift with K from 30 C to 1000 C."""
    tips = {}
    for ratio in (30, 1000):
        probes, report = _probes(tmp_path, cases.beam_scene([10, 1, 1], ratio), f"k{ratio}")
        tips[ratio] = float(probes["tip"]["uz"])
    assert 3.0 < tips[30] < 5.0
    assert tips[1000] == pytest.approx(tips[30], rel=0.03)
