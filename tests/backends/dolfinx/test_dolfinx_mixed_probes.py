"""Probes of the mixed formulation on both backends: the stress at a point is the energy
part's plus the containing element's pressure p_e, the same on scikit-fem and DOLFINx."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[3] / "benchmarks"))
import mechanics_cases as cases  # noqa: E402

from netdsl.api import run_scene  # noqa: E402


def _tip(tmp_path: Path, backend: str, formulation: str) -> dict:
    scene = tmp_path / f"{backend}_{formulation}.toml"
    # a point inside one element: on a face or edge each backend may take another cell, and
    # the gradient (so F, E and σ) of the P2 solution jumps between cells
    scene.write_text(cases.beam_scene([10, 1, 1], 1000, formulation).replace(
        "tip = [10.0, 0.5, 1.0]", "tip = [9.7, 0.37, 0.61]"))
    out = tmp_path / f"{backend}_{formulation}"
    run_scene(scene, out, backend=backend)
    with open(out / "probes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: float(v) for k, v in rows[-1].items() if k != "probe"}


def test_mixed_probes_agree_across_backends_and_carry_the_element_pressure(tmp_path):
    """The Land et al. cantilever on 10 x 1 x 1 hexahedra at K = 1000 C: the tip's u and σ
    agree between the backends (to the Newton tolerance of two different paths), and the
    mixed σ differs from the displacement formulation's by more than that (its volumetric
    part is the element's pressure, not the pointwise one)."""
    sk, dx = (_tip(tmp_path, b, "mixed") for b in ("skfem", "dolfinx"))
    keys = [k for k in sk if k.startswith(("u", "sigma_"))]
    a, b = np.array([sk[k] for k in keys]), np.array([dx[k] for k in keys])
    scale = {k: max(abs(sk[j]) for j in keys if j[0] == k[0]) for k in keys}
    assert all(abs(sk[k] - dx[k]) <= 1e-6 * scale[k] for k in keys), (a, b)
    assert sk["uz"] > 3.0
    other = _tip(tmp_path, "skfem", "displacement")
    assert abs(other["sigma_xx"] - sk["sigma_xx"]) > 1e-3 * scale["sigma_xx"]
