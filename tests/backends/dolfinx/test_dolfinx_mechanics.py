"""DOLFINx backend: vertex mapping, growth mechanics against analytic solutions, diffusion,
and serial = 2-rank MPI results."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

pytest.importorskip("dolfinx")

from petsc4py import PETSc  # noqa: E402

from netdsl.backends.dolfinx import Diffusion, GrowthMechanics  # noqa: E402
from netdsl.errors import SolverError  # noqa: E402
from netdsl.meshes import graft_mesh, tube_mesh  # noqa: E402

C1, K = 1.6667, 1.0
ROLLERS = {"x0": 0, "y0": 1, "z0": 2}
HERE = Path(__file__).parent


def growth_tensor(growth, theta, n):
    n = np.asarray(n, float)
    nn = np.outer(n, n)
    if growth == "line":
        return np.eye(3) + (theta - 1) * nn
    if growth == "area":
        return np.sqrt(theta) * np.eye(3) + (1 - np.sqrt(theta)) * nn
    return theta * np.eye(3)


def test_linear_theta_and_facets_round_trip_through_the_vertex_map():
    mesh = graft_mesh(3, 2, 4)
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS)
    theta = 1 + 0.1 * mesh.points[:, 0] + 0.2 * mesh.points[:, 1] + 0.3 * mesh.points[:, 2]
    V1, vmap = mech.discretization.V1, mech.discretization.vmap
    local = vmap.to_local(V1, theta)
    ids = vmap.p1_input_ids(V1)
    assert np.allclose(V1.tabulate_dof_coordinates()[:, :3], mesh.points[ids], atol=1e-14)
    n_owned = V1.dofmap.index_map.size_local
    assert np.array_equal(vmap.to_input(V1, local[:n_owned]), theta)
    # the P1 field equals the linear function at the dof coordinates
    x = V1.tabulate_dof_coordinates()
    assert np.allclose(local, 1 + 0.1 * x[:, 0] + 0.2 * x[:, 1] + 0.3 * x[:, 2], atol=1e-14)
    assert len(vmap.facets(mesh.boundaries["z1"])) == len(mesh.boundaries["z1"])
    with pytest.raises(ValueError, match="not facets"):
        vmap.facets(np.array([[0, 1, mesh.num_vertices - 1]]))


@pytest.mark.parametrize("growth,direction", [("line", (0, 0, 1)), ("line", (1, 0, 0)),
                                              ("area", (0, 0, 1)), ("area", (0, 1, 0)),
                                              ("volume", (0, 0, 1))])
def test_free_homogeneous_growth_is_stress_free_with_u_from_Fg(growth, direction):
    mesh = graft_mesh(2, 2, 3)
    theta = 1.3
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth=growth,
                           direction=direction, c1=C1, K=K, rollers=ROLLERS, rtol=1e-13,
                           atol=1e-14, itol=1e-13)
    info = mech.solve(np.full(mesh.num_vertices, theta))
    assert info.residuals[-1] < 1e-10
    f = mech.vertex_fields()
    Fg = growth_tensor(growth, theta, direction)
    Jg = np.linalg.det(Fg)
    assert np.abs(f["u"] - mesh.points @ (Fg - np.eye(3)).T).max() < 1e-10
    assert np.abs(f["sigma"]).max() < 1e-10 and np.abs(f["tr_sigma"]).max() < 1e-10
    assert np.allclose(f["Jg"], Jg, atol=1e-12) and np.allclose(f["J"], Jg, atol=1e-10)
    assert np.allclose(f["Je"], 1.0, atol=1e-10)
    assert mech.volume() == pytest.approx(Jg * mesh.volume(), rel=1e-10)


def test_axially_constrained_bar_under_line_growth_matches_the_analytic_stress():
    """F = diag(a, a, 1), Fe = diag(a, a, 1/θ): σ_xx = 0 fixes a, σ_zz follows from W."""
    mesh = graft_mesh(2, 2, 4)
    theta = 1.2
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="line",
                           rollers={**ROLLERS, "z1": 2}, rtol=1e-13, atol=1e-14)
    mech.solve(np.full(mesh.num_vertices, theta))
    f = mech.vertex_fields()
    # tau_e = 2 c1 (Be - I) + K ln Je I, sigma = tau_e / Je, Je = a^2 / theta
    a = brentq(lambda s: 2 * C1 * (s**2 - 1) + K * np.log(s**2 / theta), 0.5, 2.0, xtol=1e-15)
    Je = a**2 / theta
    szz = (2 * C1 * (1 / theta**2 - 1) + K * np.log(Je)) / Je
    assert szz < -0.5  # compressive, MPa
    assert np.abs(f["u"][:, :2] - (a - 1) * mesh.points[:, :2]).max() < 1e-10
    assert np.abs(f["u"][:, 2]).max() < 1e-12
    assert np.abs(f["sigma"][:, [0, 1, 3, 4, 5]]).max() < 1e-10
    assert np.abs(f["sigma"][:, 2] - szz).max() < 1e-10 * abs(szz)
    assert np.allclose(f["Je"], Je, atol=1e-10)


def lame_cylinder_error(nr, nc, p=1e-4):
    """Max relative error of u_r against plane-strain Lamé (λ = K, μ = 2 c1), and tr σ."""
    mesh = tube_mesh(nr, nc, 2)
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="area",
                           rollers={"x0": 0, "y0": 1, "z0": 2, "z3": 2},
                           pressure_surface="inner")
    mech.solve(np.ones(mesh.num_vertices), pressure=p)
    f = mech.vertex_fields()
    lam, mu, a, b = K, 2 * C1, 0.5, 0.65
    B = p * a**2 * b**2 / (2 * mu * (b**2 - a**2))
    A = p * a**2 / (2 * (lam + mu) * (b**2 - a**2))
    r = np.linalg.norm(mesh.points[:, :2], axis=1)
    ur = np.einsum("ij,ij->i", f["u"][:, :2], mesh.points[:, :2]) / r
    exact = A * r + B / r
    return np.abs(ur - exact).max() / exact.max(), f["tr_sigma"] / ((6 * lam + 4 * mu) * A)


def test_pressurized_thick_cylinder_matches_lame_and_converges():
    err_coarse, _ = lame_cylinder_error(2, 12)
    err_fine, tr_ratio = lame_cylinder_error(3, 20)
    assert err_fine < 2e-3 and err_fine < err_coarse / 2   # faceted circle: O(h^2)
    assert np.abs(tr_ratio - 1).max() < 0.05


def test_failed_newton_raises_and_restores_the_last_converged_state():
    mesh = graft_mesh(2, 2, 3)
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers={**ROLLERS, "z1": 2})
    mech.solve(np.full(mesh.num_vertices, 1.1))
    before = mech.vertex_fields()
    mech.newton_options = replace(mech.newton_options, max_iterations=1)
    with pytest.raises(SolverError, match="did not converge"):
        mech.solve(np.full(mesh.num_vertices, 1.5))
    after = mech.vertex_fields()
    for key in before:
        assert np.array_equal(before[key], after[key])
    with pytest.raises(SolverError, match="theta"):
        mech.solve(np.zeros(mesh.num_vertices))


def test_diffusion_conserves_mass_and_spreads_with_variance_2Dt():
    """A Gaussian centred at the corner (0,0,0): the zero-flux planes x, y, z = 0 act as
    mirrors, so the second moment about the corner grows by 2 D t per direction."""
    mesh = graft_mesh(12, 12, 24)
    D, dt, steps, s0 = np.array([1e-3, 0.0]), 0.1, 10, 0.08
    op = Diffusion(mesh.points, mesh.tets, D)
    x = mesh.points
    c = np.repeat(np.exp(-(x**2).sum(1) / (2 * s0**2))[:, None], 2, axis=1)
    m0 = op.total(c)

    def variance(c):
        return (op.mass[:, None] * c[:, :1] * x**2).sum(0) / (op.mass @ c[:, 0])

    v0 = variance(c)
    for _ in range(steps):
        c = op.step(c, dt)
    assert np.allclose(op.total(c), m0, rtol=1e-12, atol=0)
    assert np.array_equal(c[:, 1], np.exp(-(x**2).sum(1) / (2 * s0**2)))  # D = 0: unchanged
    growth = variance(c) - v0
    assert np.allclose(growth, 2 * D[0] * dt * steps, rtol=0.03)


def test_diffusion_with_many_step_sizes_does_not_fill_petscs_options():
    """Error-controlled runs make a factorization per step size; the solver options go out of
    PETSc's 512-entry database once read (before, a run with diffusion stopped with 'Number of
    options 512 < max number of options 512' after about 60 step sizes)."""
    mesh = graft_mesh(2, 2, 3)
    op = Diffusion(mesh.points, mesh.tets, np.array([1e-2]))
    c = np.ones((len(mesh.points), 1))
    for dt in np.linspace(0.01, 0.5, 300):
        c = op.step(c, float(dt))
    assert np.allclose(c, 1.0)


@pytest.mark.skipif(shutil.which("mpirun") is None and not os.environ.get("CI"),
                    reason="mpirun not found (in CI this fails instead)")
def test_two_ranks_give_the_serial_volume_and_vertex_fields(tmp_path):
    from tests.backends.dolfinx.mpi_case import run_cases

    out = tmp_path / "mpi.npz"
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OPENBLAS_NUM_THREADS="1")
    subprocess.run(["mpirun", "-n", "2", sys.executable, str(HERE / "mpi_case.py"), str(out)],
                   check=True, env=env, timeout=600, capture_output=True)
    parallel = np.load(out)
    serial = run_cases()
    assert set(parallel.files) == set(serial)
    # one process factors by PARDISO, two by MUMPS: the same equilibria to Newton's tolerance
    # (error estimate 1e-9 of |u|), so compared against each field's scale
    for key, value in serial.items():
        scale = max(np.abs(value).max(), 1e-300)
        assert np.abs(parallel[key] - value).max() <= 1e-7 * scale, key


def test_backend_builds_the_driver_operators_from_settings():
    from netdsl.backend import MechanicsSettings
    from netdsl.backends.dolfinx import DolfinxBackend

    mesh = graft_mesh(2, 2, 2)
    backend = DolfinxBackend()
    backend.check()
    mech = backend.mechanics(mesh, MechanicsSettings(growth="line", direction=(0, 0, 1),
                                                     c1=C1, K=K, rollers=ROLLERS))
    mech.solve(np.full(mesh.num_vertices, 1.2))
    assert mech.volume() == pytest.approx(1.2 * mesh.volume(), rel=1e-9)
    diff = backend.diffusion(mesh, [1e-2])
    c = diff.step(mesh.points[:, :1].copy(), 0.1)
    assert diff.total(c) == pytest.approx(diff.total(mesh.points[:, :1]), rel=1e-12)


@pytest.mark.parametrize("order", [1, 2])
def test_dof_keys_name_vertices_and_edge_midpoints(order):
    mesh = graft_mesh(2, 2, 3)
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS,
                           element_order=order)
    disc = mech.discretization
    keys = disc.vmap.dof_keys(disc.V)
    a, b = keys // mesh.num_vertices, keys % mesh.num_vertices
    x = disc.V.tabulate_dof_coordinates()
    assert np.allclose(x, 0.5 * (mesh.points[a] + mesh.points[b]), atol=1e-14)
    assert (order == 2) == np.any(a != b)


def test_state_restores_into_a_new_solver():
    tube = tube_mesh(1, 4, 3)
    kw = dict(growth="area", rollers={"x0": 0, "y0": 1, "z0": 2, "z3": 2},
              pressure_surface="inner")
    theta = 1 + 0.2 * np.exp(-tube.points[:, 2] ** 2)
    first = GrowthMechanics(tube.points, tube.tets, tube.boundaries, **kw)
    first.solve(theta, pressure=0.016)
    second = GrowthMechanics(tube.points, tube.tets, tube.boundaries, **kw)
    second.restore(first.state())
    assert second.solve(theta, pressure=0.016).iterations == 0
    for key, value in first.vertex_fields().items():
        assert np.array_equal(second.vertex_fields()[key], value), key
    assert second.volume() == first.volume()


def test_upwinded_diffusion_matches_skfem_and_stays_nonnegative_on_the_obtuse_tube():
    from netdsl.backends.skfem.diffusion import Diffusion as SkfemDiffusion
    mesh = tube_mesh(1, 5, 15)
    D = np.array([1e-3, 1e-5])
    c = np.zeros((mesh.num_vertices, 2))
    c[mesh.num_vertices // 2] = 1.0
    ours, theirs = Diffusion(mesh.points, mesh.tets, D), SkfemDiffusion(mesh.points, mesh.tets, D)
    a, b = c.copy(), c.copy()
    for _ in range(20):
        a, b = ours.step(a, 0.05), theirs.step(b, 0.05)
        assert a.min() >= 0.0
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


def test_p1_displacement_matches_skfem_and_its_state_round_trips():
    from netdsl.backends.skfem import GrowthMechanics as SkfemMechanics
    mesh = tube_mesh(1, 5, 15)
    kw = dict(growth="area", rollers={"x0": 0, "y0": 1, "z0": 2}, pressure_surface="inner",
              element_order=1)
    theta = 1 + 0.2 * np.exp(-mesh.points[:, 2] ** 2)
    ours = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, **kw)
    theirs = SkfemMechanics(mesh.points, mesh.tets, mesh.boundaries, **kw)
    for m in (ours, theirs):
        m.solve(theta, pressure=0.01)
    a, b = ours.vertex_fields(), theirs.vertex_fields()
    assert np.abs(a["u"] - b["u"]).max() < 1e-6 * np.abs(b["u"]).max()
    state = ours.state()
    assert state["u"].shape == (mesh.num_vertices, 3)
    again = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, **kw)
    again.restore(state)
    np.testing.assert_array_equal(again.vertex_fields()["u"], a["u"])


@pytest.mark.parametrize("solver", ["pardiso", "mumps"])
@pytest.mark.parametrize("pressure", [0.0, 0.02])
def test_newton_krylov_on_a_kept_factor_reaches_the_modified_newton_solution(
        pressure, solver, krylov_against_modified_newton):
    """solver.krylov: GMRES preconditioned by the kept factor (PARDISO's LDLᵀ of the symmetric
    part and FGMRES in one process; MUMPS, LU with a follower pressure, and PETSc's GMRES)
    gives the same states as modified Newton, with fewer factorizations."""
    runs = krylov_against_modified_newton(GrowthMechanics, lambda m: m.vertex_fields()["u"],
                                          pressure, linear_solver=solver)
    np.testing.assert_allclose(runs[10][0], runs[0][0], rtol=0, atol=1e-9)
    assert runs[10][1] < runs[0][1], (runs[10][1], runs[0][1])


def test_one_process_factors_by_pardiso_unless_mumps_is_asked_for():
    mesh = graft_mesh(2, 2, 2)
    kinds = {}
    for solver in (None, "mumps"):
        mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS,
                               linear_solver=solver)
        mech.solve(np.full(mesh.num_vertices, 1.2))
        kinds[solver] = (mech.linear.name == "pardiso",
                         mech.vertex_fields()["u"])
    assert kinds[None][0] and not kinds["mumps"][0]
    np.testing.assert_allclose(kinds[None][1], kinds["mumps"][1], rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="'mumps', or 'pardiso' in one process"):
        GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, linear_solver="umfpack")


def test_solves_make_no_new_petsc_vectors():
    """The discretization's work vectors serve every Newton solve (each solve's own vectors,
    left to the garbage collector, were not returned: 3.5 MB per solve on the graft reference
    mesh, 1.07 GB peak for two-way graft case 2 to t = 5 against 0.67 GB when freed)."""
    import gc

    mesh = graft_mesh(2, 2, 2)
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=ROLLERS)

    def vectors() -> int:
        gc.collect()
        return sum(isinstance(obj, PETSc.Vec) and bool(obj) for obj in gc.get_objects())

    mech.solve(np.full(mesh.num_vertices, 1.1))
    before = vectors()
    for s in (1.2, 1.3, 1.4):
        mech.solve(np.full(mesh.num_vertices, s))
    mech.vertex_fields()
    assert vectors() == before
