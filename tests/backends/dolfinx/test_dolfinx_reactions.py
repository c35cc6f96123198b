"""DOLFINx reactions: the network printed into UFL, assembled at the vertices, against the numba
kernels (rates, Jacobian, UFL's own derivative) and the hard backward-Euler cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("dolfinx")

import dolfinx  # noqa: E402
import ufl  # noqa: E402

from netdsl.backends.dolfinx import Reactions  # noqa: E402
from netdsl.chemistry.stepper import step_points  # noqa: E402
from netdsl.codegen import compile_system  # noqa: E402
from netdsl.codegen.derive import derive  # noqa: E402
from netdsl.codegen.ufl_printer import load_ufl  # noqa: E402
from netdsl.errors import SolverError  # noqa: E402
from netdsl.meshes import graft_mesh  # noqa: E402
from netdsl.language.parser import parse_network  # noqa: E402

MESH = graft_mesh(2, 2, 3)

# every function of the language, a prescribed field, a parameter and inputs X, Y, Z, t
EVERY_FUNCTION = """species U [prescribed = 0.5 + 0.4 * sin(3 * X) * cos(Y)]
species A, B, C
param k = 2.5
-> A @ k * exp(-Z) + sqrt(1 + t^2)
A -> B @ abs(X - 0.3) + 0.1 * tanh(Y) + 0.01 * tan(Z / 4)
B -> @ max(X, 0.2) + min(Y, 0.1) + log(2 + X)
U => C [n = 1.4, EC50 = 0.45]
A & !B => C
C -> @ pos(Z - 0.3) + step(X - 0.5) + 1
"""
HILL_CHAIN = ("species U [prescribed = X]\nspecies V, W\nU => V [n = 0.5, EC50 = 0.2]\n"
              "V => W [n = 0.5, EC50 = 0.2]\nV -> @ 1\nW -> @ 1\n")
STIFF = "species A, B, C\n-> A @ 1\nA -> B @ 1e6\n2 B -> C @ 1e2\nC -> @ 1e-3\n"


def system_of(text):
    return parse_network(text, file="m.net").to_ode_system()


def inputs(cs, system, t=0.7):
    """Input columns [nv, nf]: X, Y, Z from the mesh, t, prescribed columns filled."""
    fields = np.zeros((MESH.num_vertices, cs.nf))
    for j, s in enumerate(system.inputs):
        if s.name in ("X", "Y", "Z"):
            fields[:, j] = MESH.points[:, "XYZ".index(s.name)]
        elif s.name == "t":
            fields[:, j] = t
    return cs.prescribe(fields)


def random_states(ns, seed=0):
    c = np.random.default_rng(seed).uniform(0.0, 1.2, (MESH.num_vertices, ns))
    c[::7] = 0.0                                        # Hill and pos at exactly zero
    return c


def test_printed_rates_and_jacobian_equal_the_numba_kernels_at_every_vertex(kernel_cache):
    system = system_of(EVERY_FUNCTION)
    cs = compile_system(system, kernel_cache)
    op = Reactions(MESH.points, MESH.tets, system)
    c, fields = random_states(cs.ns), inputs(cs, system)
    # with c_old = c the per-vertex residual is -dt * rate and the block I - dt J
    dt = 0.37
    op.step(c, fields, cs.p_default, dt)                  # loads fields and parameters
    op.c_old.x.array[:] = op.vmap.to_local(op.V, c)
    owned = c[op._ids]
    np.testing.assert_allclose(op._residual(owned) / -dt, cs.rates(c, fields)[op._ids],
                               rtol=1e-13, atol=1e-13)
    expected = np.eye(cs.ns) - dt * cs.jacobian(c, fields)[op._ids]
    np.testing.assert_allclose(op._blocks(owned), expected, rtol=1e-12, atol=1e-12)


def test_printed_jacobian_equals_ufls_derivative_of_the_printed_rates():
    system = system_of(EVERY_FUNCTION)
    rates, jacobian = load_ufl(system, derive(system))
    op = Reactions(MESH.points, MESH.tets, system)
    cs = compile_system(system)
    op.x.x.array[:] = op.vmap.to_local(op.X, inputs(cs, system))
    op.c.x.array[:] = op.vmap.to_local(op.V, random_states(cs.ns, seed=1) + 0.05)
    c = [op.c[k] for k in range(cs.ns)]
    x = [op.x[j] for j in range(cs.nf)]
    p = [op.p[k] for k in range(len(system.params))]
    f, J = rates(c, x, p), jacobian(c, x, p)
    v, w = ufl.TestFunction(op.V), ufl.TrialFunction(op.V)
    dx = ufl.Measure("dx", domain=op.V.mesh, metadata={"quadrature_degree": 2})
    F = sum(f[k] * v[k] for k in range(cs.ns)) * dx
    printed = sum(J[k][m] * w[m] * v[k] for k in range(cs.ns) for m in range(cs.ns)
                  if J[k][m] is not None) * dx
    A, B = (dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(a))
            for a in (printed, ufl.derivative(F, op.c, w)))
    A.assemble(), B.assemble()
    a, b = A.convert("dense").getDenseArray(), B.convert("dense").getDenseArray()
    assert np.count_nonzero(np.abs(b) > 1e-6) > 3 * len(b)        # couples species
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


@pytest.mark.parametrize("text", [EVERY_FUNCTION, HILL_CHAIN], ids=["every_function", "hill"])
@pytest.mark.parametrize("dt", [1e-3, 1.0, 1e3])
def test_backward_euler_step_matches_the_ode_backend(text, dt, kernel_cache):
    system = system_of(text)
    cs = compile_system(system, kernel_cache)
    op = Reactions(MESH.points, MESH.tets, system)
    c0, fields = random_states(cs.ns, seed=2), inputs(cs, system)
    c1 = op.step(c0, fields, cs.p_default, dt)
    assert np.all(c1 >= 0)
    np.testing.assert_allclose(c1 - c0, dt * cs.rates(c1, fields), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(c1, step_points(cs, c0, fields, None, dt), rtol=1e-9,
                               atol=1e-12)


def test_sqrt_like_hill_chain_from_zero_with_tiny_inputs_converges(kernel_cache):
    """n = 0.5 Hill terms starting from c = 0: the residual is sqrt-like near the root."""
    system = system_of(HILL_CHAIN)
    cs = compile_system(system, kernel_cache)
    op = Reactions(MESH.points, MESH.tets, system)
    fields = np.zeros((MESH.num_vertices, cs.nf))
    fields[:, cs.input_index("X")] = np.geomspace(1e-12, 1.0, MESH.num_vertices)
    fields = cs.prescribe(fields)
    c0 = np.zeros((MESH.num_vertices, cs.ns))
    for dt in (1e-3, 1.0, 1e3):
        c1 = op.step(c0, fields, cs.p_default, dt)
        assert np.all(c1 >= 0) and np.all(np.isfinite(c1))
        np.testing.assert_allclose(c1 - c0, dt * cs.rates(c1, fields), rtol=1e-9, atol=1e-14)


def test_stiff_network_in_one_step_over_the_whole_span_reaches_the_steady_state():
    system = system_of(STIFF)
    op = Reactions(MESH.points, MESH.tets, system)
    c = op.step(np.zeros((MESH.num_vertices, 3)), np.zeros((MESH.num_vertices, 0)), [], 1e9)
    assert np.all(c >= 0)
    np.testing.assert_allclose(c, np.tile([1e-6, math.sqrt(1 / 200), 500.0], (len(c), 1)),
                               rtol=1e-5)


def test_a_newton_that_runs_out_of_iterations_names_the_vertex():
    system = system_of(STIFF)
    op = Reactions(MESH.points, MESH.tets, system, max_iter=1)
    with pytest.raises(SolverError, match=r"UFL reactions\) did not converge at vertex 0 "):
        op.step(np.zeros((MESH.num_vertices, 3)), np.zeros((MESH.num_vertices, 0)), [], 1e9)


def test_a_step_without_a_solution_is_a_solver_error_not_a_value():
    """dA/dt = A with dt = 1: A_new = A_old + A_new has no solution for A_old = 1."""
    system = system_of("species A [init = 1]\nA -> 2 A @ 1\n")
    op = Reactions(MESH.points, MESH.tets, system)
    with pytest.raises(SolverError, match="did not converge at vertex 0 "):
        op.step(np.ones((MESH.num_vertices, 1)), np.zeros((MESH.num_vertices, 0)), [], 1.0)
    c = op.step(np.ones((MESH.num_vertices, 1)), np.zeros((MESH.num_vertices, 0)), [], 0.5)
    np.testing.assert_allclose(c, 2.0, rtol=1e-12)             # A_new = A_old / (1 - dt)


def test_the_driver_steps_the_chemistry_with_the_backends_ufl_reactions(tmp_path):
    from netdsl.backends.dolfinx import DolfinxBackend
    from netdsl.driver.stepper import GrowthStepper
    from netdsl.driver.timing import Timer
    from netdsl.scene.plan import make_plan
    from netdsl.scene.schema import load_scene

    plan = make_plan(load_scene("models/aneurysm_case1.toml", {"mesh.resolution": "1"}))
    run = GrowthStepper(plan, DolfinxBackend(), Timer())
    assert isinstance(run.scheme.reactions, Reactions)
    c0 = run.state.c.copy()
    c1 = run.scheme.chemistry(c0, 0.05, 0.05)
    kernels = compile_system(plan.system)
    np.testing.assert_allclose(c1, step_points(kernels, c0, run.parts.inputs.columns,
                                               run.parts.p, 0.05),
                               rtol=1e-10, atol=1e-13)
    assert c1.max() > 0.01                        # TGFb switched MAPK and Smad on
