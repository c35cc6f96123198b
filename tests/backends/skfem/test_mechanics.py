"""GrowthMechanics: patch tests, analytic uniaxial strain, tangent, Newton, Lamé, failures."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq
from skfem import MeshTet

from netdsl.backends.skfem import GrowthMechanics
from netdsl.errors import SolverError

C1, K = 1.6667, 1.0
ROLLERS = {"x0": 0, "y0": 1, "z0": 2}


def box(n=(2, 2, 3), size=(0.5, 0.5, 1.0)):
    m = MeshTet.init_tensor(*[np.linspace(0, s, k + 1) for s, k in zip(size, n)])
    f = m.facets[:, m.boundary_facets()].T
    c = m.p.T[f].mean(axis=1)
    sets = {}
    for i, ax in enumerate("xyz"):
        sets[ax + "0"] = f[np.isclose(c[:, i], 0)]
        sets[ax + "1"] = f[np.isclose(c[:, i], size[i])]
    return m.p.T.copy(), m.t.T.copy(), sets


def cylinder_octant(nr=4, nt=16, ri=0.5, ro=1.0, length=0.25):
    m = MeshTet.init_tensor(np.linspace(ri, ro, nr + 1), np.linspace(0, np.pi / 2, nt + 1),
                            np.linspace(0, length, 2))
    r, phi, z = m.p
    f = m.facets[:, m.boundary_facets()].T
    c = m.p.T[f].mean(axis=1)
    sets = {"inner": f[np.isclose(c[:, 0], ri)], "y0": f[np.isclose(c[:, 1], 0)],
            "x0": f[np.isclose(c[:, 1], np.pi / 2)], "z0": f[np.isclose(c[:, 2], 0)],
            "z1": f[np.isclose(c[:, 2], length)]}
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z]), m.t.T.copy(), sets


@pytest.fixture(scope="module")
def block():
    return box()


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("growth,direction", [("line", (0, 0, 1)), ("area", (0, 0, 1)),
                                              ("area", (1, 0, 0)), ("volume", (0, 0, 1))])
def test_free_homogeneous_growth_is_stress_free(block, growth, direction, order):
    points, tets, sets = block
    mech = GrowthMechanics(points, tets, sets, growth=growth, direction=direction, rollers=ROLLERS,
                           rtol=1e-13, itol=1e-13, element_order=order)
    theta = 1.35
    mech.solve(np.full(len(points), theta))
    n = np.asarray(direction, float)
    Fg = {"line": np.eye(3) + (theta - 1) * np.outer(n, n),
          "area": np.sqrt(theta) * np.eye(3) + (1 - np.sqrt(theta)) * np.outer(n, n),
          "volume": theta * np.eye(3)}[growth]
    f = mech.vertex_fields()
    np.testing.assert_allclose(f["u"], points @ (Fg - np.eye(3)).T, atol=1e-11)
    assert np.abs(f["sigma"]).max() < 1e-10
    np.testing.assert_allclose(f["Je"], 1.0, atol=1e-11)
    np.testing.assert_allclose(f["J"], np.linalg.det(Fg), rtol=1e-11)
    np.testing.assert_allclose(mech.volume(), 0.25 * np.linalg.det(Fg), rtol=1e-11)


def test_line_growth_bar_with_axial_rollers_gives_uniaxial_strain_stress(block):
    """Axial stretch held at 1, lateral faces free: F = diag(λ, λ, 1), Fe = diag(λ, λ, 1/θ).
    λ solves P_xx = 2c1(λ − 1/λ) + K ln(λ²/θ)/λ = 0; σ_zz = (2c1(1/θ² − 1) + K ln Je) / Je."""
    points, tets, sets = block
    theta = 1.6
    mech = GrowthMechanics(points, tets, sets, growth="line", rollers={**ROLLERS, "z1": 2},
                           rtol=1e-13, itol=1e-13)
    mech.solve(np.full(len(points), theta))
    lam = brentq(lambda s: 2 * C1 * (s - 1 / s) + K * np.log(s * s / theta) / s, 0.5, 2.0,
                 xtol=1e-15)
    Je = lam**2 / theta
    szz = (2 * C1 * (1 / theta**2 - 1) + K * np.log(Je)) / Je
    f = mech.vertex_fields()
    np.testing.assert_allclose(f["sigma"][:, 2], szz, rtol=1e-10)
    assert np.abs(f["sigma"][:, [0, 1, 3, 4, 5]]).max() < 1e-10
    np.testing.assert_allclose(f["u"][:, 0], (lam - 1) * points[:, 0], atol=1e-11)
    np.testing.assert_allclose(f["Je"], Je, rtol=1e-10)
    assert szz < 0                                      # compressed: growth is blocked


def test_line_growth_fully_confined_block():
    """All six faces on rollers: F = I, Fe = diag(1, 1, 1/θ), σ = θ K ln(1/θ) I + axial term."""
    points, tets, sets = box((1, 1, 2))
    rollers = {**ROLLERS, "x1": 0, "y1": 1, "z1": 2}
    mech = GrowthMechanics(points, tets, sets, growth="line", rollers=rollers, rtol=1e-13,
                           itol=1e-13)
    theta = 1.3
    mech.solve(np.full(len(points), theta))
    Je = 1 / theta
    sxx = K * np.log(Je) / Je
    szz = (2 * C1 * (1 / theta**2 - 1) + K * np.log(Je)) / Je
    f = mech.vertex_fields()
    np.testing.assert_allclose(f["sigma"][:, :3], np.tile([sxx, sxx, szz], (len(points), 1)),
                               rtol=1e-10)
    assert np.abs(f["u"]).max() < 1e-12


@pytest.mark.parametrize("pressure", [0.0, 0.3])
def test_tangent_matches_central_differences(pressure):
    points, tets, sets = box((2, 1, 2))
    mech = GrowthMechanics(points, tets, sets, growth="area", direction=(0.6, 0, 0.8),
                           rollers={"z0": 2, "x0": 0, "y0": 1}, pressure_surface="x1")
    rng = np.random.default_rng(1)
    mech.set_loads(1.0 + 0.5 * rng.random(len(points)), pressure)
    disc = mech.discretization
    u = 0.02 * rng.standard_normal(disc.space.ndof)
    u[disc.constrained] = 0.0
    _, Kmat, _ = disc.assemble(u)
    h = 1e-6                                   # FD error measured ∝ h² (exact tangent)
    for _ in range(5):
        v = rng.standard_normal(disc.space.ndof)
        v[disc.constrained] = 0.0
        fd = (disc.assemble(u + h * v, False)[0] - disc.assemble(u - h * v, False)[0]) / (2 * h)
        np.testing.assert_allclose(Kmat @ v, fd, atol=1e-7 * np.abs(fd).max())
    if pressure:
        assert abs(Kmat - Kmat.T).max() > 1e-3            # follower load: nonsymmetric


def test_newton_converges_quadratically(block):
    points, tets, sets = block
    mech = GrowthMechanics(points, tets, sets, growth="line", rollers=ROLLERS, rtol=1e-14,
                           reuse_factorization=False)
    theta = 1 + 0.8 * np.exp(-4 * (points[:, 0] ** 2 + points[:, 1] ** 2)) * points[:, 2]
    r = np.array(mech.solve(theta).residuals)
    # the single-precision factor's directions are exact to ~1e-6 relative: below ~1e-9 of the
    # first residual that floor, not the quadratic term, sets the reduction (seen: an order of
    # 1.796 from 2.4e-7 to 1.8e-13 with MKL on an AMD EPYC)
    r = r[r > 1e-9 * r[0]]
    orders = np.log(r[2:] / r[1:-1]) / np.log(r[1:-1] / r[:-2])
    assert orders[-1] > 1.8, r


@pytest.mark.parametrize("order, tolerance, stress_tolerance", [(2, 0.01, 0.03),
                                                                (1, 0.06, 0.2)])  # P1: σ constant
def test_pressurized_thick_cylinder_matches_lame(order, tolerance, stress_tolerance):
    """Plane strain (rollers on z = 0 and z = L), λ = K, μ = 2c1:
    u_r = A r + B / r, A = p ri² / (2(λ+μ)(ro² − ri²)), B = p ri² ro² / (2μ(ro² − ri²))."""
    ri, ro, p = 0.5, 1.0, 1e-4
    points, tets, sets = cylinder_octant(ri=ri, ro=ro)
    mech = GrowthMechanics(points, tets, sets, growth="area",
                           rollers={"x0": 0, "y0": 1, "z0": 2, "z1": 2}, pressure_surface="inner",
                           element_order=order)
    mech.solve(np.ones(len(points)), pressure=p)
    lam, mu = K, 2 * C1
    A = p * ri**2 / (2 * (lam + mu) * (ro**2 - ri**2))
    B = p * ri**2 * ro**2 / (2 * mu * (ro**2 - ri**2))
    r = np.hypot(points[:, 0], points[:, 1])
    f = mech.vertex_fields()
    ur = (f["u"][:, 0] * points[:, 0] + f["u"][:, 1] * points[:, 1]) / r
    exact = A * r + B / r
    assert np.abs(ur - exact).max() < tolerance * exact.max()
    assert np.abs(f["u"][:, 2]).max() < 1e-14
    # trace of Cauchy stress in plane strain: (σrr + σθθ)(1 + ν) = 2A·2(λ+μ)·(1 + λ/(2(λ+μ)))
    tr_exact = 4 * (lam + mu) * A * (1 + lam / (2 * (lam + mu)))
    interior = (r > ri + 0.1) & (r < ro - 0.1)
    np.testing.assert_allclose(f["tr_sigma"][interior], tr_exact, rtol=stress_tolerance)


def test_p1_lame_displacement_converges_at_second_order():
    ri, ro, p = 0.5, 1.0, 1e-4
    lam, mu = K, 2 * C1
    A = p * ri**2 / (2 * (lam + mu) * (ro**2 - ri**2))
    B = p * ri**2 * ro**2 / (2 * mu * (ro**2 - ri**2))
    errors = []
    for nr, nt in ((4, 16), (8, 32)):
        points, tets, sets = cylinder_octant(nr=nr, nt=nt, ri=ri, ro=ro)
        mech = GrowthMechanics(points, tets, sets, growth="area", element_order=1,
                               rollers={"x0": 0, "y0": 1, "z0": 2, "z1": 2},
                               pressure_surface="inner")
        mech.solve(np.ones(len(points)), pressure=p)
        u = mech.vertex_fields()["u"]
        r = np.hypot(points[:, 0], points[:, 1])
        ur = (u[:, 0] * points[:, 0] + u[:, 1] * points[:, 1]) / r
        errors.append(np.abs(ur - (A * r + B / r)).max())
    assert errors[1] < errors[0] / 2.5     # h halved: ratio 2.8 seen (faceted inner wall)


def test_invalid_theta_raises_and_keeps_state(block):
    points, tets, sets = block
    mech = GrowthMechanics(points, tets, sets, rollers=ROLLERS)
    mech.solve(np.full(len(points), 1.2))
    u = mech.u.copy()
    bad = np.full(len(points), 1.2)
    bad[0] = -0.1
    with pytest.raises(SolverError, match="theta"):
        mech.solve(bad)
    np.testing.assert_array_equal(mech.u, u)


def test_newton_failure_raises_and_restores_last_converged_state(block):
    points, tets, sets = block
    mech = GrowthMechanics(points, tets, sets, rollers=ROLLERS)
    theta0 = 1 + 0.1 * points[:, 2]
    mech.solve(theta0)
    options = mech.newton_options
    mech.newton_options = replace(options, max_iterations=2)
    u, vol = mech.u.copy(), mech.volume()
    with pytest.raises(SolverError, match="did not converge"):
        mech.solve(1 + 2.0 * points[:, 2] * np.exp(-10 * points[:, 0] ** 2))
    np.testing.assert_array_equal(mech.u, u)
    np.testing.assert_array_equal(mech.theta, theta0)
    assert mech.volume() == vol
    mech.newton_options = options                           # the caller cuts the step and retries
    info = mech.solve(1 + 0.3 * points[:, 2] * np.exp(-10 * points[:, 0] ** 2))
    assert info.iterations >= 1 and info.residuals[-1] < info.residuals[0]


def test_factorization_reuse_converges_to_same_solution(block):
    points, tets, sets = block
    theta = 1 + 0.5 * points[:, 2] * np.exp(-8 * points[:, 1] ** 2)
    ref = GrowthMechanics(points, tets, sets, rollers=ROLLERS, rtol=1e-12,
                          reuse_factorization=False)
    mod = GrowthMechanics(points, tets, sets, rollers=ROLLERS, rtol=1e-12,
                          reuse_factorization=True)
    for s in (0.5, 1.0):
        ref.solve(1 + s * (theta - 1))
        info = mod.solve(1 + s * (theta - 1))
    assert info.factorizations <= 1
    np.testing.assert_allclose(mod.u, ref.u, atol=1e-10)


@pytest.mark.parametrize("pressure", [0.0, 0.02])
def test_newton_krylov_on_a_kept_factor_reaches_the_modified_newton_solution(
        pressure, krylov_against_modified_newton):
    """solver.krylov: FGMRES preconditioned by the kept LDLᵀ factor of the tangent's symmetric
    part gives the same states as modified Newton (also with the nonsymmetric follower-pressure
    tangent), with fewer factorizations."""
    runs = krylov_against_modified_newton(GrowthMechanics, lambda m: m.u.copy(), pressure)
    np.testing.assert_allclose(runs[10][0], runs[0][0], rtol=0, atol=1e-9)
    assert runs[10][1] < runs[0][1], (runs[10][1], runs[0][1])


def test_the_coupling_fields_alone_equal_those_of_the_full_set(block):
    """vertex_fields(("J", "tr_sigma")) (the driver's request between outputs) returns those
    two fields, equal to the full set's, on an incompatibly grown (stressed) block."""
    points, tets, sets = block
    mech = GrowthMechanics(points, tets, sets, growth="line", direction=(0, 0, 1),
                           rollers=ROLLERS)
    mech.solve(1.0 + 0.3 * np.exp(-4 * (points[:, 0] + points[:, 1]) ** 2))
    part = mech.vertex_fields(("J", "tr_sigma"))           # its quadrature values, kept
    full = mech.vertex_fields()
    mech.u = mech.u.copy()                                 # same state, values computed anew
    again = mech.vertex_fields(("J", "tr_sigma"))
    assert set(part) == {"J", "tr_sigma"}
    assert np.ptp(full["tr_sigma"]) > 1e-2
    for name in part:
        np.testing.assert_allclose(part[name], full[name], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(again[name], full[name], rtol=1e-13, atol=1e-15)


def test_new_growth_invalidates_the_kept_coupling_values(block):
    """After set_loads at the same displacement the kept J, tr σ of the last assembly are
    stale (Fg changed): vertex_fields computes them for the new growth."""
    points, tets, sets = block
    mech = GrowthMechanics(points, tets, sets, growth="line", direction=(0, 0, 1),
                           rollers=ROLLERS)
    mech.solve(1.0 + 0.3 * np.exp(-4 * (points[:, 0] + points[:, 1]) ** 2))
    before = mech.vertex_fields(("J", "tr_sigma"))["tr_sigma"]
    mech.set_loads(mech.theta * 1.1)
    after = mech.vertex_fields(("J", "tr_sigma"))["tr_sigma"]
    full = mech.vertex_fields()["tr_sigma"]
    np.testing.assert_allclose(after, full, rtol=1e-13, atol=1e-15)
    assert np.max(np.abs(after - before)) > 1e-2
