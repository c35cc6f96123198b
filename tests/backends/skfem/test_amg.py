"""solver.linear = "amg" on scikit-fem: the rigid-body near-null space, the preconditioned
Krylov solves of the P2 tangent, a scene against the direct solver, and the diffusion."""

import numpy as np
import pytest
from skfem import MeshTet

from netdsl import api
from netdsl.backends.skfem import GrowthMechanics
from netdsl.backends.skfem.diffusion import RTOL, Diffusion
from netdsl.backends.skfem.linsolve import make_linear_solver, rigid_body_modes
from netdsl.meshes import graft_mesh
from netdsl.output.reader import read_run

ROLLERS = {"x0": 0, "y0": 1, "z0": 2}


def graft(n=(3, 3, 5)):
    m = graft_mesh(*n)
    return m.points, m.tets, m.boundaries


def test_rigid_body_modes_span_the_kernel_of_an_unconstrained_p2_stiffness():
    points, tets, sets = graft()
    disc = GrowthMechanics(points, tets, sets).discretization      # no constraints
    assert disc.constrained.size == 0
    _, K, _ = disc.assemble(disc.zero())                           # the stress-free reference
    B = rigid_body_modes(disc.space.coords, np.ones(disc.space.ndof, bool))
    assert B.shape == (disc.space.ndof, 6)
    assert np.abs(K @ B).max() <= 1e-13 * np.abs(K).max() * np.abs(B).max()
    assert np.linalg.matrix_rank(B) == 6


def test_rigid_body_modes_vanish_on_constrained_dofs():
    points, tets, sets = graft()
    disc = GrowthMechanics(points, tets, sets, rollers=ROLLERS).discretization
    free = np.ones(disc.space.ndof, bool)
    free[disc.constrained] = False
    B = rigid_body_modes(disc.space.coords, free)
    assert np.all(B[disc.constrained] == 0.0)
    assert np.all(np.abs(B[free]).sum(axis=1) > 0)


def grown_tangent(pressure_surface=None, pressure=0.0):
    """(discretization, tangent, a load) at the equilibrium of a graft grown by θ = 1 + 0.3 z
    (with a follower pressure on the facets `pressure_surface`)."""
    points, tets, sets = graft((4, 4, 7))
    mech = GrowthMechanics(points, tets, sets, rollers=ROLLERS,
                           pressure_surface=pressure_surface)
    mech.solve(1.0 + 0.3 * points[:, 2], pressure)
    disc = mech.discretization
    _, K, _ = disc.assemble(mech.u)
    load = np.cos(2.0 * disc.space.coords).ravel()
    load[disc.constrained] = 0.0
    return disc, K, load


@pytest.mark.parametrize("rtol", [1e-1, 1e-4, 1e-8])
def test_amg_cg_solves_a_grown_p2_tangent_to_the_asked_residual(rtol):
    disc, K, R = grown_tangent()
    free = np.ones(disc.space.ndof, bool)
    free[disc.constrained] = False
    solver, record = make_linear_solver("amg", disc.space.ndof,
                                        lambda: rigid_body_modes(disc.space.coords, free),
                                        symmetric=True)
    x = solver.solve(K, R, rtol)
    assert np.linalg.norm(K @ x - R) <= rtol * np.linalg.norm(R)
    assert (record.name, record.setups) == ("amg-cg", 1)
    assert 1 <= record.krylov <= 4 * max(1.0, -np.log10(rtol)) + 4


def test_amg_gmres_solves_a_tangent_with_a_follower_pressure():
    disc, K, R = grown_tangent("x1", 0.05)
    assert abs(K - K.T).max() > 1e-8 * abs(K).max()              # not symmetric
    free = np.ones(disc.space.ndof, bool)
    free[disc.constrained] = False
    solver, record = make_linear_solver("amg", disc.space.ndof,
                                        lambda: rigid_body_modes(disc.space.coords, free),
                                        symmetric=False)
    x = solver.solve(K, R, 1e-8)
    assert np.linalg.norm(K @ x - R) <= 1e-8 * np.linalg.norm(R)
    assert record.name == "amg-gmres" and record.krylov <= 60


def test_amg_uses_cg_while_a_tangent_with_a_pressure_surface_is_symmetric():
    disc, K, R = grown_tangent("x1", 0.0)          # the surface carries no pressure
    free = np.ones(disc.space.ndof, bool)
    free[disc.constrained] = False
    solver, record = make_linear_solver("amg", disc.space.ndof,
                                        lambda: rigid_body_modes(disc.space.coords, free),
                                        symmetric=False)
    assert record.name == "amg-gmres"
    x = solver.solve(K, R, 1e-8)
    assert np.linalg.norm(K @ x - R) <= 1e-8 * np.linalg.norm(R)
    assert record.name == "amg-cg"


def test_a_graft_scene_with_amg_agrees_with_the_direct_solver(tmp_path):
    scene = "models/graft_case1.toml"
    settings = {"mesh.divisions": [4, 4, 7], "time.end": 2.0}
    runs = {}
    for choice in ("direct", "amg"):
        api.run_scene(scene, tmp_path / choice, settings={**settings, "solver.linear": choice})
        runs[choice] = read_run(tmp_path / choice)
    assert runs["amg"].report["linear_solver"]["name"] == "amg-cg"
    assert runs["amg"].report["linear_solver"]["krylov_iterations"] > 0
    direct, amg = runs["direct"].summary, runs["amg"].summary
    assert list(direct) == list(amg)
    for column in direct:
        a, b = np.asarray(direct[column], float), np.asarray(amg[column], float)
        scale = max(np.abs(a).max(), 1e-300)
        assert np.abs(a - b).max() <= 1e-6 * scale, column


def test_diffusion_with_amg_agrees_with_the_direct_solver_and_conserves_mass():
    mesh = graft_mesh(6, 6, 10)
    D = np.array([1e-2, 1e-4])
    direct = Diffusion(mesh.points, mesh.tets, D, linear="direct")
    amg = Diffusion(mesh.points, mesh.tets, D, linear="amg")
    assert (direct.linear, amg.linear) == ("direct", "amg")
    c = np.zeros((mesh.num_vertices, 2))
    c[np.argmin(np.linalg.norm(mesh.points - [0.25, 0.25, 0.5], axis=1))] = 1.0
    c[:, 1] += 0.5 * mesh.points[:, 2]
    total = direct.total(c)
    cd, ca = c.copy(), c.copy()
    for dt in (0.1, 0.1, 0.05):
        cd, ca = direct.step(cd, dt), amg.step(ca, dt)
    assert np.abs(ca - cd).max() <= 100 * RTOL * np.abs(cd).max()
    np.testing.assert_allclose(amg.total(ca), total, rtol=1e-13, atol=0)
    assert Diffusion(mesh.points, mesh.tets, D).linear == "direct"      # auto at this size
    big = graft_mesh(20, 20, 60)                                          # 26,901 vertices
    assert Diffusion(big.points, big.tets, D[:1]).linear == "direct"
    bigger = graft_mesh(20, 20, 70)                                       # 31,311 vertices
    assert Diffusion(bigger.points, bigger.tets, D[:1]).linear == "amg"
