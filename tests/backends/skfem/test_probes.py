"""Point probes on scikit-fem (tests/backends/probe_checks.py)."""

from netdsl.backends.skfem import GrowthMechanics
from tests.backends.probe_checks import check_affine_probes, displacement, theta_of


def make(mesh, settings, order):
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries,
                           **{**settings.solver_arguments(), "element_order": order})
    mech.u = displacement(mech.discretization.space.coords).ravel()
    mech.set_loads(theta_of(mesh.points))
    return mech


def test_affine_fields_and_the_law_stress_at_points_on_skfem():
    check_affine_probes(make)
