"""Hard cases stay numerically stable, or fail with a clear, located error.

Kinetics and Hill terms go through the public path (.net text -> parse_network ->
to_ode_system -> compile_system -> step_points); diffusion through the skfem Diffusion operator;
scenes through `netdsl.cli.main` and `netdsl.driver.run_plan` on the coarse meshes, short spans.
"""

import csv
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from netdsl.driver import manager as driver
from netdsl.chemistry.stepper import step_points
from netdsl.chemistry.wellmixed import simulate_well_mixed
from netdsl.backends.skfem.diffusion import Diffusion
from netdsl.cli import main
from netdsl.codegen import compile_system
from netdsl.errors import ModelError, NetdslError, SolverError
from netdsl.network.functions import hill_dc_value, hill_value
from netdsl.meshes import builtin_mesh
from netdsl.language.parser import parse_network
from netdsl.scene.plan import make_plan
from netdsl.scene.schema import load_scene

GRAFT1, GRAFT2, ANEURYSM1 = ("models/graft_case1.toml", "models/graft_case2.toml",
                             "models/aneurysm_case1.toml")


def compiled(text: str, cache, overrides=None):
    return compile_system(parse_network(text, file="m.net").to_ode_system(overrides), cache)


def summary(folder):
    with open(folder / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def final_fields(folder):
    with h5py.File(folder / "fields.h5", "r") as h5:
        step = h5[sorted(k for k in h5 if k.startswith("step_"))[-1]]
        return {k: step[k][...] for k in step}


def simulate(tmp_path, name, scene, *settings):
    """Run a scene on the coarse mesh; returns (status, output folder)."""
    out = tmp_path / name
    args = ["simulate", scene, "--resolution", "coarse", "--out", str(out)]
    for s in settings:
        args += ["--set", s]
    return main(args), out


# ----------------------------------------------------------------------------- stiff kinetics

STIFF = """species A, B, C
-> A @ 1
A -> B @ 1e6
2 B -> C @ 1e2
C -> @ 1e-3
"""
# plain mass action 1e2 B^2 consuming two B: A* = 1e-6, B* = sqrt(1/200), C* = 500
STIFF_STEADY = np.array([1e-6, math.sqrt(1 / 200), 500.0])


def test_stiff_network_one_step_over_the_whole_span(kernel_cache):
    cs = compiled(STIFF, kernel_cache)
    c = step_points(cs, np.zeros((1, 3)), np.zeros((1, 0)), None, 1e9)[0]
    assert np.all(c >= 0)
    np.testing.assert_allclose(c, STIFF_STEADY, rtol=1e-5)


def test_stiff_network_large_steps_are_monotone_and_bounded(kernel_cache):
    cs = compiled(STIFF, kernel_cache)
    for dt in (1e-7, 1e-3, 1.0, 1e3):   # 1e-7 resolves A's time scale, 1e3 skips over C's
        c, history = np.zeros((1, 3)), []
        for _ in range(20):
            c = step_points(cs, c, np.zeros((1, 0)), None, dt)
            history.append(c[0])
        h = np.array(history)
        assert np.all(h >= 0) and np.all(np.diff(h, axis=0) >= -1e-12 * h[1:])
        assert np.all(h <= STIFF_STEADY * (1 + 1e-9))


def test_stiff_network_adaptive_reaches_steady_state(kernel_cache):
    cs = compiled(STIFF, kernel_cache)
    t, c = simulate_well_mixed(cs, np.zeros(3), [], None, 2e4, 1e3, rtol=1e-8, atol=1e-14)
    assert np.all(c >= 0) and np.all(np.diff(c, axis=0) >= -1e-9 * np.abs(c[1:]))
    np.testing.assert_allclose(c[-1], STIFF_STEADY, rtol=1e-6)   # C: 500 (1 - e^-20)


# ----------------------------------------------------------------------------- Hill terms

HILL = """species U [prescribed = X]
species Y8, Yh, Z8, Zh
U => Y8 [n = 8, EC50 = 0.5]
U => Yh [n = 0.5, EC50 = 0.2]
Y8 => Z8 [n = 8, EC50 = 0.5]
Yh => Zh [n = 0.5, EC50 = 0.2]
Y8 -> @ 1
Yh -> @ 1
Z8 -> @ 1
Zh -> @ 1
"""
def x_fields(cs, x):
    """Input columns [N, nf] with X = x and the prescribed columns filled."""
    fields = np.zeros((len(x), cs.nf))
    fields[:, cs.input_index("X")] = x
    return cs.prescribe(fields)


NEAR_ZERO = np.array([-1e-3, -1e-300, 0.0, 5e-324, 1e-300, 1e-100, 1e-12, 1e-6, 0.2, 0.5, 1.0,
                      1.5])


def test_hill_n8_and_n05_near_zero_values_and_jacobians(kernel_cache):
    cs = compiled(HILL, kernel_cache)
    y8, yh, z8, zh = (cs.state_names.index(s) for s in ("Y8", "Yh", "Z8", "Zh"))
    x = cs.input_index("X")
    c = np.zeros((NEAR_ZERO.size, 4))
    c[:, y8] = c[:, yh] = NEAR_ZERO
    fields = x_fields(cs, NEAR_ZERO)
    rates, jac, dx = cs.rates(c, fields), cs.jacobian(c, fields), cs.d_inputs(c, fields)
    for a in (rates, jac, dx):
        assert np.all(np.isfinite(a))
    for i, u in enumerate(NEAR_ZERO):
        for row, col, n, ec50 in ((y8, y8, 8, 0.5), (yh, yh, 0.5, 0.2)):
            f, df = hill_value(u, n, ec50), hill_dc_value(u, n, ec50)
            # U = X clamped: production f(U); the chained species sees f(Y) with Y = U
            assert rates[i, row] == pytest.approx(f - u, rel=1e-12, abs=1e-300)
            assert dx[i, row, x] == pytest.approx(df, rel=1e-10, abs=1e-300)
            target = z8 if row == y8 else zh
            assert rates[i, target] == pytest.approx(f, rel=1e-12, abs=1e-300)
            assert jac[i, target, col] == pytest.approx(df, rel=1e-10, abs=1e-300)
        if u <= 0:   # clamped: no production and no slope
            assert rates[i, z8] == 0 and jac[i, zh, yh] == 0 and dx[i, yh, x] == 0


def _hill_chain(n: float, ec50: float) -> str:
    return (f"species U [prescribed = X]\nspecies V, W\nU => V [n = {n}, EC50 = {ec50}]\n"
            f"V => W [n = {n}, EC50 = {ec50}]\nV -> @ 1\nW -> @ 1\n")


def _backward_euler_from_zero(cs, u):
    for dt in (1e-3, 1.0, 1e3):
        fields = x_fields(cs, u)
        c0 = np.zeros((u.size, 2))
        c1 = step_points(cs, c0, fields, None, dt)
        assert np.all(c1 >= 0) and np.all(np.isfinite(c1))
        np.testing.assert_allclose(c1 - c0, dt * cs.rates(c1, fields), rtol=1e-9, atol=1e-14)


def test_hill_n8_chain_backward_euler_from_zero_converges(kernel_cache):
    _backward_euler_from_zero(compiled(_hill_chain(8, 0.5), kernel_cache),
                              np.array([1e-12, 1e-6, 0.3, 1.0]))


def test_hill_n05_chain_backward_euler_from_zero_with_a_large_input(kernel_cache):
    _backward_euler_from_zero(compiled(_hill_chain(0.5, 0.2), kernel_cache),
                              np.array([0.3, 1.0]))


def test_hill_n05_chain_backward_euler_from_zero_with_a_small_input(kernel_cache):
    _backward_euler_from_zero(compiled(_hill_chain(0.5, 0.2), kernel_cache),
                              np.array([1e-12, 1e-6]))


@pytest.mark.parametrize("n, ec50", [(1, 0.5), (2, 0.5 ** 0.5), (1.2, 0.7), (1, 1.0)])
def test_hill_singular_ec50_is_a_model_error_naming_the_line(n, ec50):
    text = f"species A, B\n-> A @ 1\nA -> @ 1\nA => B [n = {n!r}, EC50 = {ec50!r}]\nB -> @ 1\n"
    with pytest.raises(ModelError, match=r"EC50") as info:
        parse_network(text, file="m.net").to_ode_system()
    assert info.value.line == 4 and "m.net:4" in str(info.value)


def test_hill_singular_ec50_through_a_parameter_override(kernel_cache):
    text = "species A, B\nparam E = 0.3\n-> A @ 1\nA -> @ 1\nA => B [n = 1, EC50 = E]\nB -> @ 1\n"
    net = parse_network(text, file="m.net")
    with pytest.raises(ModelError, match="EC50") as info:
        net.to_ode_system({"E": 0.5})
    assert info.value.line == 5
    cs = compile_system(net.to_ode_system(), kernel_cache)
    with pytest.raises(NetdslError, match="EC50"):
        cs.params(np.array([0.5]))


@pytest.mark.parametrize("n", [0.5, 1.0, 1.2, 8.0])
def test_hill_ec50_just_below_the_singular_value(kernel_cache, n):
    ec50 = 0.5 ** (1 / n) * (1 - 1e-9)       # B ~ 1e9: large but finite
    text = (f"species U [prescribed = X]\nspecies V\nU => V [n = {n!r}, EC50 = {ec50!r}]\n"
            "V -> @ 1\n")
    cs = compiled(text, kernel_cache)
    u = np.array([0.0, 1e-9, 0.1, ec50, 1.0, 2.0])
    fields = x_fields(cs, u)
    rates = cs.rates(np.zeros((u.size, 1)), fields)[:, 0]
    assert np.all(np.isfinite(rates)) and np.all(np.isfinite(cs.d_inputs(np.zeros((6, 1)),
                                                                         fields)))
    np.testing.assert_allclose(rates, [hill_value(x, n, ec50) for x in u], rtol=1e-9)
    assert rates[0] == 0 and rates[3] == pytest.approx(0.5, rel=1e-6) and \
        rates[4] == pytest.approx(1.0, rel=1e-9)


# ----------------------------------------------------------------------------- diffusion

@pytest.mark.parametrize("kind, level, bias, ratio", [("graft", 1, None, 3.0),
                                                       ("graft", 2, "center", 10.0)])
def test_diffusion_conserves_mass_and_stays_nonnegative_on_graft_meshes(kind, level, bias,
                                                                        ratio):
    mesh = builtin_mesh(kind, level, bias=bias, ratio=ratio)
    D = np.array([1e-10, 1e-8, 1e-5, 1e-3, 1.0])     # mm^2/year
    op = Diffusion(mesh.points, mesh.tets, D)
    c = np.zeros((mesh.num_vertices, D.size))
    c[mesh.num_vertices // 2] = 1.0                   # a point source: the hardest start
    c[:, -1] += np.random.default_rng(0).random(mesh.num_vertices)
    total = op.total(c)
    for dt in (1e-3, 0.05, 1.0, 1e3):
        for _ in range(5):
            c = op.step(c, dt)
            assert np.all(c.min(axis=0) >= -1e-12 * c.max(axis=0))
            np.testing.assert_allclose(op.total(c), total, rtol=1e-10)


def test_diffusion_on_the_curved_tube_stays_nonnegative():
    # the Kuhn split of curved hexes has obtuse tets (positive off-diagonal stiffness); plain
    # lumped P1 dipped to -1.5e-3 of the maximum near a point source at D = 1e-3. The upwinded
    # stiffness keeps c >= 0 and the mass exact
    mesh = builtin_mesh("tube", 1)
    D = np.array([1e-8, 1e-5, 1e-3])
    op = Diffusion(mesh.points, mesh.tets, D)
    c = np.zeros((mesh.num_vertices, D.size))
    c[mesh.num_vertices // 2] = 1.0
    for _ in range(40):
        c = op.step(c, 0.05)
        assert c.min() >= 0.0
        np.testing.assert_allclose(op.total(c), op.total(c[:, :1]).repeat(3), rtol=1e-10)
    assert np.all(c.max(axis=0) < 1.0) and np.ptp(c[:, 2]) < np.ptp(c[:, 0])


def _chemistry_scene(tmp_path, D: float):
    """The graft network on the coarse mesh without growth: chemistry and diffusion only."""
    path = tmp_path / f"chem_{D:g}.toml"
    path.write_text(f'model = "{Path("models/graft.net").resolve()}"\n'
                    '[mesh]\nbuiltin = "graft"\nresolution = "coarse"\n'
                    '[time]\nend = 1.0\ndt = 0.1\noutput_every = 0.1\n'
                    f'[parameters]\nDc = {D!r}\n')
    return path


@pytest.mark.slow
def test_diffusivity_sweep_without_growth_no_oscillation_more_uniform(tmp_path):
    spread, fields = [], {}
    for D in (0.0, 1e-12, 1e-8, 1e-5, 1e-3):
        out = tmp_path / f"D{D:g}"
        assert main(["simulate", str(_chemistry_scene(tmp_path, D)), "--out", str(out)]) == 0
        s = summary(out)
        for sp in "ABC":
            assert np.all(s[f"{sp}_min"] >= -1e-12 * s[f"{sp}_max"].max())
        fields[D] = final_fields(out)
        spread.append(s["C_max"][-1] - s["C_min"][-1])
    assert all(a >= b * (1 - 1e-9) for a, b in zip(spread, spread[1:])), spread
    # the D -> 0 limit of the reaction-diffusion path is the nodal ODE path
    np.testing.assert_allclose(fields[1e-12]["C"], fields[0.0]["C"], rtol=1e-9, atol=1e-15)


# ----------------------------------------------------------------------------- two-way feedback

STRONG = ("a_amp=10", "b=0.01", "time.end=2.0", "time.dt=0.2", "time.output_every=2.0")


def test_strong_two_way_feedback_converges_or_names_the_step(tmp_path, capsys):
    """graft case 2, a_amp = 10, b = 0.01: s jumps 11x as tr sigma crosses 0.3 MPa near
    t = 1.8 year. There 5 relaxed fixed-point iterations are not enough (SolverError naming
    t = 1.8, relative change 5e-5 > 1e-6), 30 converge. The plain stagger (1 iteration, no
    convergence check by design) does not oscillate in time but lags one step and
    under-predicts A by ~35 %."""
    status, _ = simulate(tmp_path, "it5", GRAFT2, *STRONG, "coupling.iterations=5")
    err = capsys.readouterr().err
    assert status == 2 and "fixed-point iteration did not converge at t = 1.8 year" in err
    a_max = {}
    for k in (1, 30):
        status, out = simulate(tmp_path, f"it{k}", GRAFT2, *STRONG, f"coupling.iterations={k}")
        assert status == 0
        s = summary(out)
        assert all(np.all(np.isfinite(v)) for v in s.values())
        a_max[k] = s["A_max"][-1]
    assert a_max[1] < 0.8 * a_max[30]


def test_aitken_relaxation_converges_where_the_picard_iteration_cycles(tmp_path, capsys):
    # b = 0.001: at t = 1.8 plain Picard alternates between two states (relative change
    # 0.6, 1.7, 0.6, 1.7, ...) and more iterations do not help; Aitken's relaxation converges
    settings = [s for s in STRONG if not s.startswith("b=")] + ["b=0.001",
                                                                 "coupling.iterations=30"]
    status, _ = simulate(tmp_path, "cycle", GRAFT2, *settings, "coupling.relaxation=none")
    assert status == 2 and "did not converge at t = 1.8 year" in capsys.readouterr().err
    status, out = simulate(tmp_path, "aitken", GRAFT2, *settings)
    assert status == 0 and 3.0 < summary(out)["A_max"][-1] < 3.6


FEEDBACK_NET = """species C
param k0 = 1
param beta = 40      # 1/MPa
-> C @ k0*exp(beta*tr_sigma)
C -> @ 1
"""
FEEDBACK_SCENE = """model = "feedback.net"
[output]
folder = "out"
[mesh]
builtin = "graft"
resolution = "coarse"
[material]
c1 = 1.6667
K = 1.0
[growth]
tensor = "line"
direction = [0, 0, 1]
species = "C"
gain = 0.5
[boundary.rollers]
x0 = "x"
y0 = "y"
z0 = "z"
z1 = "z"
[time]
end = 5.0
dt = 0.5
output_every = 0.5
scheme = "euler"
"""


def test_fixed_point_converges_monotonically_where_the_plain_stagger_oscillates(tmp_path,
                                                                               capsys):
    """Growth under a top-and-bottom clamp compresses the graft, and compression shuts off
    the production of the growth species (rate e^(40 tr sigma)). The plain stagger produces
    at the unloaded rate for a whole step, overshoots ~13x and then oscillates about the steady
    state; plain Picard diverges in the first step; the Aitken-relaxed fixed point converges
    and rises monotonically to the same steady state."""
    (tmp_path / "feedback.net").write_text(FEEDBACK_NET)
    scene = tmp_path / "feedback.toml"
    scene.write_text(FEEDBACK_SCENE)
    status, out = simulate(tmp_path, "plain", str(scene))
    assert status == 0
    plain = summary(out)["C_max"]
    status, _ = simulate(tmp_path, "picard", str(scene), "coupling.iterations=30",
                         "coupling.relaxation=none")
    assert status == 2 and "did not converge at t = 0.5 year" in capsys.readouterr().err
    status, out = simulate(tmp_path, "aitken", str(scene), "coupling.iterations=30")
    assert status == 0
    coupled = summary(out)["C_max"]
    steps = np.diff(plain[7:])           # from t = 3.5 year: -, +, -
    assert plain.max() > 10 * plain[-1] and np.all(steps[1:] * steps[:-1] < 0)   # sawtooth
    assert np.all(np.diff(coupled) > 0)
    assert plain[-1] == pytest.approx(coupled[-1], rel=0.03)


# ----------------------------------------------------------------------------- large growth

BIG = ("growth.gain=14", "time.end=2.0", "time.dt=0.1")


def test_theta_near_three_in_one_output_interval(tmp_path):
    """One mechanics solve from theta = 1 to theta_max ~ 3 gives the same equilibrium as 20
    incremental solves (hyperelastic: path independent)."""
    _, once = simulate(tmp_path, "once", GRAFT1, *BIG, "time.output_every=2.0")
    _, steps = simulate(tmp_path, "steps", GRAFT1, *BIG, "time.output_every=0.1")
    a, b = final_fields(once), final_fields(steps)
    assert a["theta"].max() > 2.9
    np.testing.assert_allclose(a["u"], b["u"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(a["J"], b["J"], rtol=1e-8)


class _FlakyBackend:
    """Wraps a backend; its mechanics fail whenever theta moves more than `limit` at once."""

    def __init__(self, backend, limit):
        self.backend, self.limit, self.failures, self.solves = backend, limit, 0, 0

    def __getattr__(self, name):
        return getattr(self.backend, name)

    def mechanics(self, mesh, settings):
        real, outer = self.backend.mechanics(mesh, settings), self

        class Flaky:
            last = np.ones(mesh.num_vertices)

            def __getattr__(self, name):
                return getattr(real, name)

            def solve(self, theta, pressure=0.0, revision=False):
                if np.max(np.abs(theta - self.last)) > outer.limit:
                    outer.failures += 1
                    raise SolverError("injected: increment too large")
                outer.solves += 1
                info = real.solve(theta, pressure, revision)
                self.last = np.array(theta)
                return info

        return Flaky()


def _run_flaky(tmp_path, monkeypatch, limit, *settings):
    overrides = dict(s.split("=", 1) for s in (*BIG, *settings, "mesh.resolution=1"))
    plan = make_plan(load_scene(GRAFT1, overrides))
    flaky = _FlakyBackend(driver.get_backend("skfem"), limit)
    monkeypatch.setattr(driver, "get_backend", lambda name: flaky)
    return driver.run(plan, tmp_path / f"flaky{limit}", progress=False), flaky


def test_step_cutting_recovers_a_failed_large_increment(tmp_path, monkeypatch):
    _, steps = simulate(tmp_path, "steps", GRAFT1, *BIG, "time.output_every=0.1")
    _, flaky = _run_flaky(tmp_path, monkeypatch, 0.6, "time.output_every=2.0")
    assert flaky.failures >= 2 and flaky.solves >= 4     # 1.9 -> halves until <= 0.6
    a = final_fields(tmp_path / "flaky0.6")
    np.testing.assert_allclose(a["u"], final_fields(steps)["u"], rtol=0, atol=1e-8)


def test_step_cutting_gives_up_with_the_time(tmp_path, monkeypatch):
    with pytest.raises(SolverError, match=r"t = 2 year after 0 converged parts .* halved 3 times"):
        _run_flaky(tmp_path, monkeypatch, 0.1, "time.output_every=2.0", "solver.max_cuts=3")


@pytest.mark.parametrize("every", ["2.0", "0.1"])
def test_theta_to_zero_stops_with_time_and_place(tmp_path, capsys, every):
    # gain -14 with C rising: theta = 1 - 14 C reaches 0 near t = 1.3 year
    status, out = simulate(tmp_path, f"neg{every}", GRAFT1, "growth.gain=-14", "time.end=2.0",
                           "time.dt=0.1", f"time.output_every={every}")
    err = capsys.readouterr().err
    assert status == 2 and "theta = " in err and "<= 0 at t = 1.3 year" in err
    assert "(X, Y, Z) = (" in err
    s = summary(out)   # the outputs written before the failure are complete and finite
    assert all(np.all(np.isfinite(v)) for v in s.values()) and s["theta_min"].min() > 0


# ----------------------------------------------------------------------------- coarse and biased

@pytest.mark.parametrize("bias", [[], ['mesh.bias="center"', "mesh.bias_ratio=10"]],
                         ids=["tube-level1", "tube-level1-bias10"])
def test_coarse_tube_one_element_through_the_wall_converges(tmp_path, bias):
    status, out = simulate(tmp_path, "tube", ANEURYSM1, "time.end=4.0", "time.dt=0.5",
                           "time.output_every=2.0", *bias)
    assert status == 0
    s = summary(out)
    assert all(np.all(np.isfinite(v)) for v in s.values())
    assert 2.6 < s["J_max"][-1] < 2.9 and s["inner_radius_z0"][-1] > 0.6


def test_highly_biased_graft_converges(tmp_path):
    status, out = simulate(tmp_path, "graft", GRAFT1, 'mesh.bias="center"', "mesh.bias_ratio=10",
                           "time.end=4.0", "time.dt=0.25", "time.output_every=2.0")
    assert status == 0
    s = summary(out)
    assert np.all(np.isfinite(s["J_max"])) and s["J_max"][-1] > 1.3
