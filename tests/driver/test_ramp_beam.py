"""A slender cantilever under a follower pressure (after Land et al. 2015, "Verification of
cardiac mechanics software", Proc. R. Soc. A 471, problem 1, with the built-in neo-Hookean law
instead of Guccione's): 10 × 1 × 1 mm, fixed at x = 0, 4e-6 MPa on z = 0, c1 = 0.001 MPa. Its
large bending made the first full Newton step raise ‖R‖ and the monotone line search fail at
ramp step 1; the default ramp (10 steps) and Newton settings now converge, and the tip deflection
converges with the mesh."""

import json

import meshio
import numpy as np
import pytest

from netdsl.cli import main
from netdsl.meshes import graft_mesh


def _beam(tmp_path, n, K):
    """Run the beam on n × n/10 × n/10 hexes (6 tets each, P2) with bulk modulus K (MPa);
    returns (tip z-deflection (mm), run.json)."""
    g = graft_mesh(n, n // 10, n // 10)                # [0,0.5]² × [0,1], scaled to the beam
    meshio.write(tmp_path / "beam.vtu",
                 meshio.Mesh(g.points * [20.0, 2.0, 1.0], [("tetra", g.tets)]))
    (tmp_path / "beam.net").write_text("species A\n")
    (tmp_path / "beam.toml").write_text(
        'model = "beam.net"\nbackend = "skfem"\n[mesh]\nfile = "beam.vtu"\n'
        f'[material]\nc1 = 0.001\nK = {K}\n[boundary]\nfixed = ["x0"]\n'
        '[boundary.pressure]\nsurface = "z0"\nvalue = 4e-6\n[time]\nend = 1.0\ndt = 1.0\n')
    out = tmp_path / "out"
    assert main(["simulate", str(tmp_path / "beam.toml"), "--out", str(out)]) == 0
    with meshio.xdmf.TimeSeriesReader(str(out / "fields.xdmf")) as reader:
        points, _ = reader.read_points_cells()
        _, data, _ = reader.read_data(reader.num_steps - 1)
    tip = np.isclose(points[:, 0], 10.0)
    return float(data["u"][tip, 2].mean()), json.loads((out / "run.json").read_text())


@pytest.mark.parametrize("n, K, tip", [(10, 0.06, 7.011336), (20, 0.06, 7.552125),
                                       (10, 2.0, 6.685188), (20, 2.0, 7.372594)])
def test_the_beam_converges_with_the_default_ramp_and_newton_settings(tmp_path, n, K, tip):
    deflection, report = _beam(tmp_path, n, K)
    # the absolute stop (1e-12·μ·L², 2e-13 N here) leaves ~1e-5 of the tip to the Newton path
    assert deflection == pytest.approx(tip, rel=1e-4)
    stops = report["newton_stops"]
    assert set(stops) == {"residual", "absolute", "increment", "round-off"}
    assert sum(stops.values()) >= 3            # ramp steps and the two output times


@pytest.mark.slow
def test_the_tip_deflection_converges_with_the_mesh(tmp_path):
    tips = [_beam(tmp_path / str(n), n, 0.06)[0] for n in (10, 20, 40)
            if (tmp_path / str(n)).mkdir() is None]
    assert abs(tips[2] - tips[1]) < abs(tips[1] - tips[0]) / 3
