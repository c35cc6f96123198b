"""Strain energies as text (netdsl.mechanics.laws): built-in laws against closed-form stresses,
tangents against finite differences (also across the fibre switch), checks of user energies,
direction fields, and the scene keys that select them."""

import math
import textwrap

import numpy as np
import pytest
from scipy.optimize import brentq

from netdsl.errors import SceneError
from netdsl.mechanics import directions, laws, material

RNG = np.random.default_rng(15)
MR = laws.builtin("mooney-rivlin", c1=0.6, c2=0.25, K=3.0)
HGO = laws.builtin("holzapfel-gasser-ogden", c1=0.5, K=4.0, k1=2.0, k2=0.8, kappa=0.0)
HGO_K = laws.builtin("holzapfel-gasser-ogden", c1=0.5, K=4.0, k1=2.0, k2=0.8, kappa=0.1)
USER = laws.user_energy("mu/2*(I1 - 3) - mu*log(J) + lam/2*log(J)^2 + q*(I2 - 3 - 2*(I1 - 3))^2",
                        mu=1.2, lam=2.5, q=0.3)
EX = np.array([1.0, 0.0, 0.0])


def stress(law, F, a=EX, b=EX):
    return material.law_stress(law, F, a, b)[0]


# -- closed-form homogeneous stresses (energies differentiated by hand) ------------------------
def mr_principal(l1, l2, l3, c1=0.6, c2=0.25, K=3.0):
    """dW/dλ_i of the compressible Mooney-Rivlin energy for F = diag(λ)."""
    lnJ = math.log(l1 * l2 * l3)
    lam = (l1, l2, l3)
    out = []
    for i in range(3):
        li, lj, lk = lam[i], lam[(i + 1) % 3], lam[(i + 2) % 3]
        out.append(2 * c1 * li + 2 * c2 * li * (lj**2 + lk**2) - 2 * (c1 + 2 * c2) / li
                   + K * lnJ / li)
    return out


def hgo_principal(l1, l2, l3, c1=0.5, K=4.0, k1=2.0, k2=0.8, kappa=0.0):
    """dW/dλ_i of HGO with both fibre families along x, F = diag(λ)."""
    lnJ = math.log(l1 * l2 * l3)
    lam = (l1, l2, l3)
    I1 = l1**2 + l2**2 + l3**2
    E = kappa * (I1 - 3) + (1 - 3 * kappa) * (l1**2 - 1)
    out = []
    for i in range(3):
        li = lam[i]
        p = 2 * c1 * li - 2 * c1 / li + K * lnJ / li
        if E > 0:
            dE = 2 * kappa * li + (2 * (1 - 3 * kappa) * li if i == 0 else 0.0)
            p += 2 * k1 * E * math.exp(k2 * E**2) * dE       # two families: 2 x k1/(2k2) ...
        out.append(p)
    return out


def _check_homogeneous(law, principal, mode, stretch, **kw):
    if mode == "uniaxial":         # λ1 = stretch, λ2 = λ3 = μ with P22 = 0
        mu = brentq(lambda m: principal(stretch, m, m, **kw)[1], 0.2, 3.0, xtol=1e-15)
        lam = (stretch, mu, mu)
    else:                          # equibiaxial: λ1 = λ2 = stretch, λ3 with P33 = 0
        l3 = brentq(lambda m: principal(stretch, stretch, m, **kw)[2], 0.2, 3.0, xtol=1e-15)
        lam = (stretch, stretch, l3)
    P = stress(law, np.diag(lam))
    expected = principal(*lam, **kw)
    scale = abs(expected[0])
    for i in range(3):
        assert abs(P[i, i] - expected[i]) <= 1e-10 * scale
    assert np.abs(P - np.diag(np.diag(P))).max() <= 1e-12 * scale
    free = (1, 2) if mode == "uniaxial" else (2,)
    for i in free:
        assert abs(P[i, i]) <= 1e-9 * scale


@pytest.mark.parametrize("mode", ["uniaxial", "equibiaxial"])
@pytest.mark.parametrize("stretch", [0.8, 1.05, 1.3, 1.6])
def test_mooney_rivlin_homogeneous_stress_is_the_closed_form(mode, stretch):
    _check_homogeneous(MR, mr_principal, mode, stretch)


@pytest.mark.parametrize("kappa", [0.0, 0.1])
@pytest.mark.parametrize("mode", ["uniaxial", "equibiaxial"])
@pytest.mark.parametrize("stretch", [0.85, 1.05, 1.2, 1.4])
def test_hgo_fibres_along_x_homogeneous_stress_is_the_closed_form(mode, stretch, kappa):
    law = HGO if kappa == 0 else HGO_K
    _check_homogeneous(law, hgo_principal, mode, stretch, kappa=kappa)


# -- tangents against central differences -------------------------------------------------------
def _fd_check(law, F, a, b, growth="line", theta=1.0, n=(0, 0, 1), h=1e-6, tol=1e-7):
    _, A = material.law_stress(law, F, a, b, theta=theta, n=n, growth=growth)
    for k in range(3):
        for l in range(3):
            dF = np.zeros((3, 3))
            dF[k, l] = h
            Pp = material.law_stress(law, F + dF, a, b, theta=theta, n=n, growth=growth)[0]
            Pm = material.law_stress(law, F - dF, a, b, theta=theta, n=n, growth=growth)[0]
            fd = (Pp - Pm) / (2 * h)
            np.testing.assert_allclose(A[:, :, k, l], fd, atol=tol * max(1, np.abs(A).max()))


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("name", ["neo-hookean", "mooney-rivlin", "hgo", "hgo-kappa", "user"])
@pytest.mark.parametrize("growth", ["area", "transverse"])
def test_tangent_matches_central_differences_at_random_f(name, growth):
    law = {"neo-hookean": laws.neo_hookean(), "mooney-rivlin": MR, "hgo": HGO,
           "hgo-kappa": HGO_K, "user": USER}[name]
    for _ in range(2):
        F = np.eye(3) + 0.25 * RNG.standard_normal((3, 3))
        if np.linalg.det(F) <= 0.2:
            F = np.eye(3) + 0.1 * RNG.standard_normal((3, 3))
        a = _unit(RNG.standard_normal(3))
        b = _unit(RNG.standard_normal(3))
        _fd_check(law, F, a, b, growth=growth, theta=1.3, n=_unit(RNG.standard_normal(3)))


@pytest.mark.parametrize("law", [HGO, HGO_K], ids=["kappa0", "kappa0.1"])
def test_hgo_fibre_switch_stress_continuous_tangent_consistent_on_each_side(law):
    # fibres along x; E = kappa (I1 - 3) + (1 - 3 kappa)(I4 - 1) changes sign near F = diag(s,1,1)
    kappa = law.parameter("kappa")

    def E(s):
        return kappa * (s**2 + 2 - 3) + (1 - 3 * kappa) * (s**2 - 1)

    s0 = brentq(E, 0.5, 1.5)                   # the switch (s0 = 1 for every kappa here)
    shear = np.array([[0, 0.02, 0], [0, 0, 0.01], [0.0, 0, 0]])
    for side in (-1, 1):
        F = np.diag([s0 + side * 1e-3, 1.0, 1.0]) + 1e-4 * shear
        _fd_check(law, F, EX, EX, h=1e-7, tol=1e-6)
    # stress continuous across the switch, tangent jumps by the fibre stiffness
    Pl = stress(law, np.diag([s0 - 1e-9, 1, 1]))
    Pr = stress(law, np.diag([s0 + 1e-9, 1, 1]))
    assert np.abs(Pl - Pr).max() < 1e-7
    Al = material.law_stress(law, np.diag([s0 - 1e-6, 1, 1]), EX, EX)[1][0, 0, 0, 0]
    Ar = material.law_stress(law, np.diag([s0 + 1e-6, 1, 1]), EX, EX)[1][0, 0, 0, 0]
    # two families, W_f ~ k1 E^2 near the switch, E = (1 - 2 kappa)(s^2 - 1): jump 8 k1 (1-2kappa)^2
    k1 = law.parameter("k1")
    assert Ar - Al == pytest.approx(8 * k1 * (1 - 2 * kappa) ** 2, rel=1e-4)


# -- fibres carried by growth: a = Fg a0 / |Fg a0| ------------------------------------------
FIBRE = laws.user_energy("c1*(I1 - 3) - 2*c1*log(J) + K/2*log(J)^2 + q/2*(I4 - 1)^2",
                         c1=0.5, K=2.0, q=3.0)


def _grown_fibre_state():
    """Line growth θ = 1.6 along z, a fibre at 35° from x towards z, a homogeneous F; the
    stress of FIBRE differentiated by hand: P = Jg ∂W/∂Fe Fg⁻ᵀ with
    ∂W/∂Fe = 2 c1 (Fe − Fe⁻ᵀ) + K ln Je Fe⁻ᵀ + 2 q (I4 − 1) Fe a⊗a."""
    c1, K, q, theta = 0.5, 2.0, 3.0, 1.6
    alpha = math.radians(35.0)
    a0 = np.array([math.cos(alpha), 0.0, math.sin(alpha)])
    n = np.array([0.0, 0.0, 1.0])
    Fg = np.eye(3) + (theta - 1) * np.outer(n, n)
    a = np.array([math.cos(alpha), 0.0, theta * math.sin(alpha)])
    a /= np.linalg.norm(a)                                    # the grown fibre
    Fe = np.array([[1.1, 0.05, 0.0], [0.02, 0.93, 0.04], [0.0, -0.03, 1.07]])
    F = Fe @ Fg
    I4 = a @ Fe.T @ Fe @ a
    Fit = np.linalg.inv(Fe).T
    dW = 2 * c1 * (Fe - Fit) + K * math.log(np.linalg.det(Fe)) * Fit \
        + 2 * q * (I4 - 1) * Fe @ np.outer(a, a)
    P = theta * dW @ np.linalg.inv(Fg).T                      # Jg = θ
    return dict(F=F, a0=a0, n=n, theta=theta, a=a, I4=I4, P=P)


def test_fibres_are_carried_by_growth_at_a_homogeneous_state():
    st = _grown_fibre_state()
    # a·Ce a = a0·C a0 / |Fg a0|² (C = FᵀF): the fibre stretch relative to the grown fibre,
    # here 1.1756, not the 1.1901 of the unturned a0·Ce a0
    C, Fg_a0 = st["F"].T @ st["F"], st["a0"] * [1.0, 1.0, st["theta"]]
    assert st["I4"] == pytest.approx(st["a0"] @ C @ st["a0"] / (Fg_a0 @ Fg_a0), rel=1e-13)
    assert st["I4"] == pytest.approx(1.1756300837, rel=1e-9)
    P, _ = material.law_stress(FIBRE, st["F"], st["a0"], st["a0"], theta=st["theta"],
                               n=st["n"], growth="line")
    np.testing.assert_allclose(P, st["P"], rtol=1e-12, atol=1e-13)
    _fd_check(FIBRE, st["F"], st["a0"], st["a0"], growth="line", theta=st["theta"],
              n=st["n"])


def test_skfem_mechanics_uses_the_grown_fibre_direction():
    from netdsl.backends.skfem import GrowthMechanics
    from netdsl.meshes import graft_mesh
    st = _grown_fibre_state()
    mesh = graft_mesh(1, 1, 1)
    a0 = directions.parse_direction([float(x) for x in st["a0"]], key="material.a0")
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="line",
                           direction=st["n"], law=FIBRE, fibres=(a0, None))
    mech.set_loads(np.full(len(mesh.points), st["theta"]))
    coords = mech.discretization.space.coords
    mech.u = (coords @ (st["F"] - np.eye(3)).T).ravel()
    sigma = st["P"] @ st["F"].T / np.linalg.det(st["F"])
    voigt = sigma[[0, 1, 2, 1, 0, 0], [0, 1, 2, 2, 2, 1]]
    fields = mech.vertex_fields()
    np.testing.assert_allclose(fields["sigma"], np.broadcast_to(voigt, (len(mesh.points), 6)),
                               rtol=1e-10, atol=1e-12)
    lo, hi = mech.extremes()["tr_sigma"]
    assert lo == pytest.approx(np.trace(sigma), rel=1e-10)
    assert hi == pytest.approx(np.trace(sigma), rel=1e-10)


def _prestretched_state(lam=1.3):
    """FIBRE with line growth θ = 1.4 along x, a natural state stretched by λ along z into the
    reference, fibre a0 at 35° from x towards z, a homogeneous F: P by hand, Fe = F Gp Fg⁻¹,
    Ψ = (θ/λ) W(Fe), a = Fg Gp⁻¹ a0 normalised."""
    c1, K, q, theta = 0.5, 2.0, 3.0, 1.4
    alpha = math.radians(35.0)
    a0 = np.array([math.cos(alpha), 0.0, math.sin(alpha)])
    Fg, Gp = np.diag([theta, 1.0, 1.0]), np.diag([1.0, 1.0, lam])
    a = Fg @ np.linalg.inv(Gp) @ a0
    a /= np.linalg.norm(a)
    F = np.array([[1.05, 0.03, 0.0], [0.01, 0.97, 0.02], [0.0, -0.02, 1.02]])
    Fe = F @ Gp @ np.linalg.inv(Fg)
    I4 = a @ Fe.T @ Fe @ a
    Fit = np.linalg.inv(Fe).T
    dW = 2 * c1 * (Fe - Fit) + K * math.log(np.linalg.det(Fe)) * Fit \
        + 2 * q * (I4 - 1) * Fe @ np.outer(a, a)
    P = theta / lam * dW @ (Gp @ np.linalg.inv(Fg)).T
    return dict(F=F, a0=a0, theta=theta, lam=lam, P=P)


def test_skfem_prestretch_of_the_natural_state_at_a_homogeneous_state():
    from netdsl.backends.skfem import GrowthMechanics
    from netdsl.meshes import graft_mesh
    st = _prestretched_state()
    mesh = graft_mesh(1, 1, 1)
    a0 = directions.parse_direction([float(x) for x in st["a0"]], key="material.a0")
    axial = directions.parse_direction("axial", key="material.prestretch_direction")
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="line",
                           direction=(1, 0, 0), law=FIBRE, fibres=(a0, None),
                           prestretch=(st["lam"], axial))
    mech.set_loads(np.full(len(mesh.points), st["theta"]))
    mech.u = (mech.discretization.space.coords @ (st["F"] - np.eye(3)).T).ravel()
    sigma = st["P"] @ st["F"].T / np.linalg.det(st["F"])
    voigt = sigma[[0, 1, 2, 1, 0, 0], [0, 1, 2, 2, 2, 1]]
    fields = mech.vertex_fields()
    np.testing.assert_allclose(fields["sigma"], np.broadcast_to(voigt, (len(mesh.points), 6)),
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fields["Jg"], st["theta"] / st["lam"], rtol=1e-12)
    assert mech.extremes()["tr_sigma"][0] == pytest.approx(np.trace(sigma), rel=1e-10)


def test_prestretch_scene_keys(tmp_path):
    plan = _plan(tmp_path, 'prestretch = 1.3\nprestretch_direction = "axial"\n')
    assert plan.mechanics.prestretch[0] == 1.3
    assert plan.mechanics.solver_arguments()["prestretch"] is plan.mechanics.prestretch
    assert _plan(tmp_path, "c1 = 1.6667\n").mechanics.prestretch is None
    for extra, key in (("prestretch = 9.0\n", "material.prestretch"),
                       ('prestretch = 1.2\nprestretch_direction = "sideways"\n',
                        "material.prestretch_direction")):
        with pytest.raises(SceneError) as info:
            _plan(tmp_path, extra)
        assert info.value.key == key


def test_the_default_law_is_the_paper_neo_hookean():
    F = np.eye(3) + 0.2 * RNG.standard_normal((3, 3))
    ex = material.constitutive_expressions("line")
    subs = {ex["theta"]: 1.0, ex["c1"]: 1.6667, ex["K"]: 1.0}
    subs.update({ex["F"][i, j]: F[i, j] for i in range(3) for j in range(3)})
    subs.update({ex["n"][i]: v for i, v in enumerate((0, 0, 1))})
    P_sym = np.array(ex["P"].evalf(subs=subs), dtype=float)
    np.testing.assert_allclose(stress(laws.neo_hookean(), F), P_sym, rtol=1e-12, atol=1e-12)


# -- checks of laws ------------------------------------------------------------------------------
NH = "c1*(I1 - 3) - 2*c1*log(J) + K/2*log(J)^2"


@pytest.mark.parametrize("table, key, words", [
    ({"energy": NH + " + q*(I4 - 1)^2", "c1": 1.0, "K": 1.0}, "material.energy",
     "undefined name(s) 'q'"),
    ({"energy": "c1*(I1 - 3)", "c1": 1.0}, "material.energy", "not stress-free"),
    ({"energy": NH + " + 0.1", "c1": 1.0, "K": 1.0}, "material.energy", "not zero"),
    ({"energy": NH + " + k*(I4 - 1)^(3/2)", "c1": 1.0, "K": 1.0, "k": 1.0}, "material.energy",
     "not differentiable"),
    ({"energy": "c1*(I1 - 3) +* K", "c1": 1.0, "K": 1.0}, "material.energy", "column 14"),
    ({"energy": "c1*(I1 - 3) + foo(J)", "c1": 1.0}, "material.energy", "unknown function"),
    ({"model": "ogden"}, "material.model", "unknown model"),
    ({"model": "mooney-rivlin", "k1": 1.0}, "material.k1", "no parameter 'k1'"),
    ({"model": "neo-hookean", "energy": NH}, "material.energy", "not both"),
])
def test_bad_laws_are_scene_errors_naming_the_key(table, key, words):
    with pytest.raises(SceneError) as err:
        laws.make_law(table, file="s.toml")
    assert err.value.key == key and words in str(err.value), str(err.value)


def test_user_energy_keeps_only_the_parameters_it_reads():
    law = laws.make_law({"energy": NH, "c1": 2.0, "K": 3.0, "unused": 9.0})
    assert law.params == ("K", "c1") and law.values == (3.0, 2.0)
    F = np.eye(3) + 0.1 * RNG.standard_normal((3, 3))
    np.testing.assert_allclose(stress(law, F),
                               material.first_piola(F, 1.0, (0, 0, 1), "line", 2.0, 3.0)[0],
                               rtol=1e-12, atol=1e-14)


# -- direction fields ----------------------------------------------------------------------------
def test_direction_keywords_and_expression_fields():
    X = np.array([[0.6, 0.0, 1.0], [0.0, 0.5, 2.0], [0.3, 0.4, 0.0]])
    circ = directions.parse_direction("circumferential", key="k")(X)
    np.testing.assert_allclose(circ, [[0, 1, 0], [-1, 0, 0], [-0.8, 0.6, 0]], atol=1e-15)
    np.testing.assert_allclose(directions.parse_direction("radial", key="k")(X)[2],
                               [0.6, 0.8, 0], atol=1e-15)
    h = directions.parse_direction("helical:29", key="k")(X)
    c, s = math.cos(math.radians(29)), math.sin(math.radians(29))
    np.testing.assert_allclose(h[0], [0, c, s], atol=1e-15)
    expr = directions.parse_direction(["-Y/sqrt(X^2+Y^2)", "X/sqrt(X^2+Y^2)", "0"], key="k")
    np.testing.assert_allclose(expr(X), circ, atol=1e-15)
    const = directions.parse_direction([0, 3, 4], key="k")
    assert const.constant == (0.0, 0.6, 0.8)
    with pytest.raises(SceneError, match="on the axis") as err:
        directions.parse_direction("radial", key="growth.direction")(np.array([[0.0, 0, 1]]))
    assert err.value.key == "growth.direction"
    for bad, words in [("spiral", "unknown direction"), (["X", "W", "0"], "'W'"),
                       ([0, 0, 0], "non-zero"), (["1", "2"], "three")]:
        with pytest.raises(SceneError, match=words):
            directions.parse_direction(bad, key="growth.direction")


# -- scene keys -------------------------------------------------------------------------------
SCENE = """
model = "{model}"
[mesh]
builtin = "tube"
divisions = [1, 2, 2]
[material]
{material}
[growth]
tensor = "area"
direction = {direction}
species = "MMP"
[boundary.rollers]
x0 = "x"
y0 = "y"
z0 = "z"
[time]
end = 0.1
dt = 0.1
"""


def _plan(tmp_path, material_text, direction="[0, 0, 1]"):
    from pathlib import Path

    from netdsl.scene.plan import make_plan
    from netdsl.scene.schema import load_scene
    model = Path(__file__).parents[2] / "models" / "aneurysm.net"
    path = tmp_path / "s.toml"
    path.write_text(SCENE.format(model=model, material=textwrap.dedent(material_text),
                                 direction=direction))
    return make_plan(load_scene(path))


def test_scene_hgo_material_and_local_growth_direction_reach_the_settings(tmp_path):
    plan = _plan(tmp_path, 'model = "holzapfel-gasser-ogden"\nk1 = 1.5\na0 = "helical:29"\n',
                 direction='"radial"')
    m = plan.mechanics
    assert m.law.model == "holzapfel-gasser-ogden" and m.law.parameter("k1") == 1.5
    a, b = m.fibres
    X = np.array([[0.5, 0.0, 1.0]])
    assert a(X)[0, 2] == pytest.approx(math.sin(math.radians(29)))
    assert b(X)[0, 2] == pytest.approx(-math.sin(math.radians(29)))
    assert m.direction_field is not None
    np.testing.assert_allclose(m.direction_field(X), [[1, 0, 0]], atol=1e-15)
    args = m.solver_arguments()
    assert args["law"] is m.law and args["direction"] is m.direction_field
    default = _plan(tmp_path, "c1 = 1.6667\n").mechanics
    assert default.law is None and default.fibres is None and default.direction_field is None
    assert "law" not in default.solver_arguments()


def test_scene_errors_for_materials_name_the_key(tmp_path):
    with pytest.raises(SceneError) as err:
        _plan(tmp_path, 'energy = "c1*(I1 - 3) - 2*c1*log(J) + K/2*log(J)^2 + kk*(I4-1)^2"\n')
    assert err.value.key == "material.energy" and "'kk'" in str(err.value)
    with pytest.raises(SceneError) as err:
        _plan(tmp_path, 'model = "holzapfel-gasser-ogden"\n')
    assert err.value.key == "material.a0"
    with pytest.raises(SceneError) as err:
        _plan(tmp_path, 'model = "holzapfel-gasser-ogden"\na0 = "helix"\n')
    assert err.value.key == "material.a0"


# -- growth laws written in the scene and local growth directions --------------------------------
def test_expression_growth_law_implicit_update_uses_the_sympy_derivative():
    from netdsl.mechanics.growth import expression_growth_law
    table = {"law": "-(theta - th_h)/tau + 0*MMP*dc", "species": "MMP", "th_h": 2.0,
             "tau": 0.5, "update": "implicit", "gain": 1.0}
    law = expression_growth_law(table, ["MMP"])
    theta0, dt = np.array([1.0, 1.5]), 0.1
    new = law.advance(theta0, np.zeros(2), dt=dt, c=np.zeros(2))
    np.testing.assert_allclose(new, (theta0 + dt * 2.0 / 0.5) / (1 + dt / 0.5), rtol=1e-14)
    assert not law.reads_mechanics
    for bad, words in [("theta + TIMP", "not 'TIMP'"), ("theta +* 2", "column 8"),
                       ("1/(theta - 1)", "not finite")]:
        with pytest.raises(SceneError, match=words) as err:
            expression_growth_law({**table, "law": bad}, ["MMP", "TIMP"])
        assert err.value.key == "growth.law"


GROWTH_SCENE = """
model = "{model}"
[mesh]
builtin = "graft"
divisions = [1, 1, 1]
element_order = 1
[growth]
tensor = "volume"
species = "MMP"
law = "(tr_sigma - s_h)/tau"
s_h = -0.3
tau = 1.0
[boundary.rollers]
x0 = "x"
x1 = "x"
y0 = "y"
y1 = "y"
z0 = "z"
z1 = "z"
[time]
end = 0.3
dt = 0.01
output_every = 0.01
"""


def test_confined_patch_with_a_user_growth_law_reaches_the_homeostatic_stress(tmp_path):
    """θ' = (tr σ − s_h)/τ, confined cube (F = I, Fe = I/θ): tr σ(θ) = 3θ³(2c1(θ⁻² − 1) −
    3K ln θ) in closed form; the run follows the staggered recursion θ ← θ + Δt (tr σ(θ) −
    s_h)/τ exactly and relaxes at the linearised rate tr σ'(θ*)/τ."""
    from pathlib import Path

    import netdsl
    model = Path(__file__).parents[2] / "models" / "aneurysm.net"
    (tmp_path / "s.toml").write_text(GROWTH_SCENE.format(model=model))
    run = netdsl.run_scene(str(tmp_path / "s.toml"), str(tmp_path / "out"))
    c1, K, s_h, tau, dt = 1.6667, 1.0, -0.3, 1.0, 0.01

    def trs(th):
        return 3 * th**3 * (2 * c1 * (th**-2 - 1) - 3 * K * math.log(th))

    theta, expected = 1.0, [1.0]
    for _ in range(30):
        theta += dt * (trs(theta) - s_h) / tau
        expected.append(theta)
    np.testing.assert_allclose(run.summary["theta_max"], expected, rtol=1e-9)
    np.testing.assert_allclose(run.summary["trsig_max"][-1], s_h, rtol=1e-3)
    star = brentq(lambda th: trs(th) - s_h, 1.0, 1.1)
    dev = np.asarray(expected) - star
    h = 1e-6
    slope = (trs(star + h) - trs(star - h)) / (2 * h)
    assert dev[-1] / dev[-2] == pytest.approx(1 + dt * slope / tau, rel=1e-3)


@pytest.mark.parametrize("growth, direction", [("transverse", "axial"), ("line", "radial")])
def test_local_growth_directions_keep_the_tube_length(growth, direction):
    from netdsl.backends.skfem import GrowthMechanics
    from netdsl.meshes import tube_mesh
    mesh = tube_mesh(1, 3, 2)
    field = directions.parse_direction(direction, key="growth.direction")
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth=growth,
                           direction=field, rollers={"x0": 0, "y0": 1, "z0": 2},
                           element_order=1)
    mech.solve(np.full(len(mesh.points), 1.2))
    u = mech.vertex_fields()["u"]
    X = mesh.points
    assert np.abs(u[:, 2]).max() < 1e-3 * 3.0                # the axial length is kept
    r0, r1 = np.hypot(*X[:, :2].T), np.hypot(*(X + u)[:, :2].T)
    inner, outer = np.isclose(r0, 0.5), np.isclose(r0, 0.65)
    if growth == "transverse":                               # Fg = diag(θ, θ, 1): stress-free
        np.testing.assert_allclose(r1, 1.2 * r0, rtol=1e-8)
        assert np.abs(u[:, 2]).max() < 1e-10
    else:                                                    # radial line growth thickens
        thickness = r1[outer].mean() - r1[inner].mean()
        assert thickness == pytest.approx(1.2 * 0.15, rel=0.05)


# -- thick-walled HGO tube against a 1-D axisymmetric plane-strain reference -------------------
def _tube_reference(law, pressures, Ri=0.5, Ro=0.65, alpha=29.0):
    """Inner radius r_i at each pressure: r(R) with F = diag(r', r/R, 1) (plane strain, ±α
    helical fibres, so P is diagonal), Div P = 0: dP_RR/dR + (P_RR − P_ΘΘ)/R = 0, by shooting
    on r_i until P_RR(R_o) = 0 (P_RR(R_i) = −p r_i/R_i, the follower pressure)."""
    import sympy as sp
    from scipy.integrate import solve_ivp
    lr, lt = sp.symbols("lr lt", positive=True)
    inv, par = laws.symbols(law.params)
    ca, sa = math.cos(math.radians(alpha)), math.sin(math.radians(alpha))
    fib = ca**2 * lt**2 + sa**2
    W = law.expression.xreplace({inv["I1"]: lr**2 + lt**2 + 1, inv["J"]: lr * lt,
                                 inv["I4"]: fib, inv["I6"]: fib,
                                 **{par[n]: v for n, v in zip(law.params, law.values)}})
    Prr, Ptt = sp.diff(W, lr), sp.diff(W, lt)
    step = {"Step": lambda x: 1.0 if x > 0 else 0.0}
    f = {k: sp.lambdify((lr, lt), e, [step, "math"]) for k, e in
         {"Prr": Prr, "Ptt": Ptt, "dr": sp.diff(Prr, lr), "dt": sp.diff(Prr, lt)}.items()}

    def rhs(R, y):
        r, rp = y
        a, b = rp, r / R
        rpp = (-(f["Prr"](a, b) - f["Ptt"](a, b)) / R - f["dt"](a, b) * (rp - r / R) / R) \
            / f["dr"](a, b)
        return [rp, rpp]

    def outer_traction(ri, p):
        lt0 = ri / Ri
        lr0 = brentq(lambda x: f["Prr"](x, lt0) + p * lt0, 0.3, 3.0, xtol=1e-14)
        sol = solve_ivp(rhs, (Ri, Ro), [ri, lr0], rtol=1e-11, atol=1e-13)
        r, rp = sol.y[:, -1]
        return f["Prr"](rp, r / Ro)

    return [brentq(lambda ri: outer_traction(ri, p), Ri * 0.9, Ri * 1.5, xtol=1e-13)
            for p in pressures]


def test_thick_walled_hgo_tube_inflation_matches_the_axisymmetric_reference():
    from netdsl.backends.skfem import GrowthMechanics
    from netdsl.meshes import tube_mesh
    law = laws.builtin("holzapfel-gasser-ogden", k1=1.0, k2=0.8393, kappa=0.1)
    pressures = [0.1, 0.2, 0.3]
    reference = _tube_reference(law, pressures)
    mesh = tube_mesh(3, 6, 1)
    fibres = (directions.parse_direction("helical:29", key="a0"),
              directions.parse_direction("helical:-29", key="b0"))
    mech = GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries, growth="area",
                           rollers={"x0": 0, "y0": 1, "z0": 2, "z3": 2},
                           pressure_surface="inner", law=law, fibres=fibres)
    inner = np.isclose(np.hypot(*mesh.points[:, :2].T), 0.5)
    ones = np.ones(len(mesh.points))
    for p_target, r_ref in zip(pressures, reference):
        for p in np.linspace(p_target - 0.1, p_target, 5)[1:]:
            mech.solve(ones, p)
        x = mesh.points + mech.vertex_fields()["u"]
        r_fe = np.hypot(*x[inner, :2].T).mean()
        assert r_fe == pytest.approx(r_ref, rel=5e-3)              # the criterion
        assert (r_fe - 0.5) == pytest.approx(r_ref - 0.5, rel=2e-2)  # and on the displacement
