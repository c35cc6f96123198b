"""Point probes on DOLFINx (tests/backends/probe_checks.py)."""

import numpy as np
import pytest

pytest.importorskip("dolfinx")

from netdsl.backends.dolfinx import GrowthMechanics  # noqa: E402
from tests.backends.probe_checks import A, C, check_affine_probes, theta_of  # noqa: E402


def make(mesh, settings, order):
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries,
                           **{**settings.solver_arguments(), "element_order": order})
    u = mech.discretization.u
    u.interpolate(lambda x: A @ x + C[:, None])
    mech.u = np.asarray(u.x.array, float).copy()              # one process: no ghosts
    mech.set_loads(theta_of(mesh.points))
    return mech


def test_affine_fields_and_the_law_stress_at_points_on_dolfinx():
    check_affine_probes(make)
