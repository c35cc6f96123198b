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
    radius is within its discretisation error of the incompressible closed form (measured:
    -2.2e-3 relative at coarse, -8.8e-5 at reference)."""
    c1, pressure = 0.05, 0.01
    exact = cases.cylinder_inner_radius(2 * c1, pressure, 0.5, 0.65)
    probes, _ = _probes(tmp_path, cases.cylinder_scene("coarse", c1, 1e4 * 2 * c1, pressure))
    assert 0.5 + float(probes["inner"]["ux"]) == pytest.approx(exact, rel=3e-3)
    assert float(probes["inner"]["uy"]) == pytest.approx(0.0, abs=1e-9)


def test_land_cantilever_converges_at_default_settings_and_the_mixed_one_does_not_lock(
        tmp_path):
    """The beam of the issue at the default ramp and Newton settings, P2, 20x2x2 hexes: the
    mixed tip deflection settles as K grows (K = 1e3 C and 1e4 C agree to 0.2 %), the
    displacement formulation's is smaller (locking; measured 3.382, 3.379 mixed and 3.044,
    3.032 displacement, mm)."""
    tips = {}
    for formulation in ("mixed", "displacement"):
        for ratio in (1000, 10000):
            probes, report = _probes(tmp_path, cases.beam_scene([20, 2, 2], ratio, formulation),
                                     f"{formulation}{ratio}")
            tips[formulation, ratio] = float(probes["tip"]["uz"])
            assert report["newton_iterations"] < 1500     # 100-700 measured: the path varies
    assert tips["mixed", 1000] == pytest.approx(3.382, rel=2e-3)
    assert tips["mixed", 10000] == pytest.approx(tips["mixed", 1000], rel=2e-3)
    assert tips["displacement", 10000] < 0.92 * tips["mixed", 10000]
