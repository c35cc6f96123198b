"""The mixed (mean-dilatation P2–P0) formulation on scikit-fem: its residual is the gradient of
the discrete energy, its tangent the residual's derivative, it equals the displacement
formulation on homogeneous states, and it does not lock."""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from netdsl.backends.skfem import GrowthMechanics
from netdsl.mechanics import laws
from tests.backends.skfem.test_mechanics import box

ENERGY = "c1*(I1bar - 3) + c2*(I2bar - 3)"
VOLUMETRIC = "K/2*log(J)^2"




def isochoric_law(K=50.0):
    return laws.make_law({"energy": ENERGY, "volumetric": VOLUMETRIC, "c1": 1.0, "c2": 0.3,
                          "K": K})


@pytest.fixture(scope="module")
def grown():
    """A mixed P2 discretization with random vertex θ (area growth along a tilted n) and a
    random displacement u (no constraints)."""
    points, tets, sets = box((2, 1, 2), (0.5, 0.5, 1.0))
    mech = GrowthMechanics(points, tets, sets, growth="area", direction=(0.6, 0, 0.8),
                           law=isochoric_law(), formulation="mixed")
    rng = np.random.default_rng(3)
    theta = 1.0 + 0.5 * rng.random(len(points))
    mech.set_loads(theta, 0.0)
    disc = mech.discretization
    return disc, theta, 0.02 * rng.standard_normal(disc.space.ndof), rng


def discrete_energy(disc, theta, u, c1=1.0, c2=0.3, K=50.0):
    """Π(u) = Σ_e ∫ Jg W_energy(Fe) dX + V_e U(Θ_e) in numpy, from scratch: area growth
    Fg⁻¹ = I/√θ + (1 − 1/√θ) n⊗n, Jg = θ at the quadrature points."""
    sp_ = disc.space
    F = sp_.gradient_at(sp_.basis, u)                            # [ne,nq,3,3]
    tq = np.einsum("eqk,ek->eq", sp_.phi1, theta[sp_.tets])
    n = np.array([0.6, 0.0, 0.8])
    r = 1 / np.sqrt(tq)[..., None, None]
    G = r * np.eye(3) + (1 - r) * np.outer(n, n)
    Fe = F @ G
    Ce = np.swapaxes(Fe, -1, -2) @ Fe
    Je = np.linalg.det(Fe)
    I1 = np.trace(Ce, axis1=-2, axis2=-1)
    I2 = (I1**2 - np.trace(Ce @ Ce, axis1=-2, axis2=-1)) / 2
    W = c1 * (Je**(-2 / 3) * I1 - 3) + c2 * (Je**(-4 / 3) * I2 - 3)
    w = sp_.wdx
    V = (w * tq).sum(axis=1)
    Theta = (w * np.linalg.det(F)).sum(axis=1) / V
    return float((w * tq * W).sum() + (V * K / 2 * np.log(Theta)**2).sum())


def test_mixed_residual_is_the_gradient_of_the_discrete_energy(grown):
    disc, theta, u, rng = grown
    R, _ = disc.residual(u)
    h = 1e-5                               # central differences of Π: error ∝ h²
    for _ in range(4):
        v = rng.standard_normal(disc.space.ndof)
        fd = (discrete_energy(disc, theta, u + h * v)
              - discrete_energy(disc, theta, u - h * v)) / (2 * h)
        assert abs(R @ v - fd) < 1e-7 * abs(fd), (R @ v, fd)


def test_mixed_tangent_matches_central_differences_and_is_symmetric(grown):
    disc, _, u, rng = grown
    _, Kmat, _ = disc.assemble(u)
    h = 1e-6
    for _ in range(4):
        v = rng.standard_normal(disc.space.ndof)
        fd = (disc.assemble(u + h * v, False)[0] - disc.assemble(u - h * v, False)[0]) / (2 * h)
        np.testing.assert_allclose(Kmat @ v, fd, atol=1e-7 * np.abs(fd).max())
    assert abs(Kmat - Kmat.T).max() < 1e-12 * abs(Kmat).max()


def test_a_homogeneous_state_has_the_residual_of_the_displacement_formulation():
    """Affine u and constant θ: J is the same at every point, so each element's mean is the
    pointwise value and both formulations give the same residual (and stress)."""
    points, tets, sets = box((2, 2, 2), (1.0, 0.7, 0.9))
    A = np.array([[1.1, 0.05, -0.02], [0.03, 0.92, 0.04], [-0.01, 0.02, 1.05]])
    fields, extremes, coupling, residuals = [], [], [], []
    for formulation in ("displacement", "mixed"):
        mech = GrowthMechanics(points, tets, sets, growth="line", direction=(0, 0, 1),
                               law=isochoric_law(), formulation=formulation)
        disc = mech.discretization
        mech.set_loads(np.full(len(points), 1.2), 0.0)
        u = (disc.space.coords @ (A - np.eye(3)).T).ravel()
        residuals.append(disc.residual(u)[0])
        mech.u = u                         # the assembly's quadrature values, then all anew
        coupling.append(mech.vertex_fields(["J", "tr_sigma"])["tr_sigma"])
        mech.set_loads(np.full(len(points), 1.2), 0.0)
        coupling.append(mech.vertex_fields(["J", "tr_sigma"])["tr_sigma"])
        fields.append(mech.vertex_fields())
        extremes.append(mech.extremes())
    scale = np.abs(residuals[0]).max()
    assert scale > 0.5                     # a stressed state (N)
    np.testing.assert_allclose(residuals[1], residuals[0], atol=1e-12 * scale)
    np.testing.assert_allclose(fields[1]["sigma"], fields[0]["sigma"], rtol=1e-12,
                               atol=1e-12 * np.abs(fields[0]["sigma"]).max())
    np.testing.assert_allclose(fields[1]["tr_sigma"], fields[0]["tr_sigma"], rtol=1e-12)
    np.testing.assert_allclose(coupling[2:], [fields[1]["tr_sigma"]] * 2, rtol=1e-12)
    assert extremes[0]["tr_sigma"][0] < -0.5                 # (min, max) over the points
    np.testing.assert_allclose(extremes[1]["tr_sigma"], extremes[0]["tr_sigma"], rtol=1e-12)


@pytest.mark.parametrize("options, message", [
    ({"element_order": 1, "law": isochoric_law()}, "needs element_order = 2"),
    ({"law": laws.neo_hookean()}, "needs a volumetric part U\\(J\\)"),
    ({"law": laws.make_law({"energy": "c1*(I1 - 3) - 2*c1*log(J)", "volumetric": VOLUMETRIC,
                            "c1": 1.0, "K": 5.0})}, "must not read J"),
])
def test_the_mixed_formulation_needs_p2_and_a_volumetric_part(options, message):
    points, tets, sets = box((1, 1, 1), (1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match=message):
        GrowthMechanics(points, tets, sets, formulation="mixed", **options)


def linear_tip_deflection(ratio, formulation, order=2):
    """Tip deflection of the 10 × 1 × 1 mm cantilever (20 × 2 × 2 hexahedra, 6 tets each;
    fixed at x = 0, a follower pressure of 1e-6 MPa on z = 0, μ = 1 MPa, K = ratio·μ) from the
    tangent at u = 0, over p L⁴ / (8 E I) of beam theory (E = 9Kμ / (3K + μ))."""
    points, tets, sets = box((20, 2, 2), (10.0, 1.0, 1.0))
    law = laws.make_law({"energy": "c1*(I1bar - 3)", "volumetric": VOLUMETRIC, "c1": 0.5,
                         "K": ratio})
    mech = GrowthMechanics(points, tets, sets, growth="volume", law=law, fixed=("x0",),
                           pressure_surface="z0", formulation=formulation,
                           element_order=order)
    disc = mech.discretization
    disc.set_loads(np.ones(len(points)), 1e-6)
    R, Kmat, _ = disc.assemble(disc.zero())
    du = spla.spsolve(Kmat.tocsc(), -R).reshape(-1, 3)
    tip = np.isclose(disc.space.coords[:, 0], 10.0)
    E = 9 * ratio / (3 * ratio + 1)
    return du[tip, 2].mean() / (1e-6 * 10.0**4 / (8 * E / 12))


def test_the_mixed_cantilever_does_not_lock():
    """From K/μ = 10 to 1e4 the mixed tip deflection changes by 0.9 %, the displacement P2 one
    drops by 3.4 % and the P1 one by 95 % (measured: mixed 1.0363, 1.0277, 1.0267, 1.0266;
    P2 0.9711, 0.9466, 0.9392, 0.9382; P1 0.2971 ... 0.01387 of beam theory; on 40 × 4 × 4
    the mixed and P2 values at K/μ = 1e4 are 0.9949 and 0.9708)."""
    ratios = (10, 100, 1e3, 1e4)
    mixed = [linear_tip_deflection(r, "mixed") for r in ratios]
    p2 = [linear_tip_deflection(r, "displacement") for r in ratios]
    p1 = [linear_tip_deflection(r, "displacement", order=1) for r in ratios[::3]]
    np.testing.assert_allclose(mixed, [1.0363, 1.0277, 1.0267, 1.0266], rtol=2e-4)
    np.testing.assert_allclose(p2, [0.9711, 0.9466, 0.9392, 0.9382], rtol=2e-4)
    np.testing.assert_allclose(p1, [0.2971, 0.01387], rtol=2e-3)
    assert mixed[0] / mixed[-1] < 1.01 and p2[0] / p2[-1] > 1.03


def test_newton_on_the_mixed_formulation_converges_quadratically():
    """Non-uniform line growth of a block on rollers at K = 130 μ: Newton steps, each
    with a fresh tangent, square the residual."""
    points, tets, sets = box((2, 2, 3), (0.5, 0.5, 1.0))
    mech = GrowthMechanics(points, tets, sets, growth="line", law=isochoric_law(K=260.0),
                           rollers={"x0": 0, "y0": 1, "z0": 2}, formulation="mixed",
                           rtol=1e-14, itol=1e-15, reuse_factorization=False)
    theta = 1 + 0.1 * np.exp(-4 * (points[:, 0] ** 2 + points[:, 1] ** 2)) * points[:, 2]
    r = np.array(mech.solve(theta).residuals)
    r = r[r > 1e-9 * r[0]]                 # above the single-precision factor's floor
    orders = np.log(r[2:] / r[1:-1]) / np.log(r[1:-1] / r[:-2])
    assert len(r) >= 4 and orders[-1] > 1.8, r
    f = mech.vertex_fields()
    assert abs(f["Je"] - 1).max() < 0.01 < abs(f["J"] - 1).max()   # the growth is in J, not Je
