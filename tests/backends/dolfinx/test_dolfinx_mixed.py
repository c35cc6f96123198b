"""DOLFINx, the mixed (mean-dilatation) formulation condensed onto the P2 displacement: its
residual is the gradient of Π = Σ_e [∫_e Jg W_energy + V_e U(Θ_e)] and its tangent the
residual's derivative (finite differences, with growth θ ≠ 1 and Dirichlet rows), it equals
the displacement formulation where J is uniform, and scikit-fem and DOLFINx solve the same
nearly incompressible problem in the displacement formulation to round-off; two MPI ranks
give the serial mixed solution."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

pytest.importorskip("dolfinx")

import dolfinx  # noqa: E402
import dolfinx.fem.petsc  # noqa: E402
import ufl  # noqa: E402
from mpi4py import MPI  # noqa: E402

from netdsl.backends.dolfinx import GrowthMechanics as DolfinxMechanics  # noqa: E402
from netdsl.backends.dolfinx.kinematics import kinematics, ufl_arguments  # noqa: E402
from netdsl.backends.skfem import GrowthMechanics as SkfemMechanics  # noqa: E402
from netdsl.mechanics import directions, laws, material, solver  # noqa: E402
from netdsl.mechanics.newton import FRESH  # noqa: E402
from netdsl.meshes import graft_mesh  # noqa: E402
from tests.backends.skfem.test_mechanics import box as _box  # noqa: E402

RNG = np.random.default_rng(303)
LAW = laws.make_law({"energy": "c1*(I1bar - 3) + c2*(I2bar - 3) + k1*(I4bar - 1)^2",
                     "volumetric": "K/2*log(J)^2", "c1": 0.5, "c2": 0.2, "k1": 0.4,
                     "K": 20.0})
HERE = Path(__file__).parent
KW = dict(law=LAW, growth="area", direction=(0.0, 0.6, 0.8),
          fibres=(directions.parse_direction([0.6, 0.0, 0.8], key="a0"), None))


def _mixed(mesh, rollers=None, **kw):
    return DolfinxMechanics(mesh.points, mesh.tets, mesh.boundaries, rollers=rollers,
                            comm=MPI.COMM_SELF, formulation="mixed", **KW, **kw)


def _dofs(disc, values) -> np.ndarray:
    """Owned dof values of a function of x (or random values) with the Dirichlet ones zero."""
    if callable(values):
        disc.u.interpolate(values)
    else:
        disc.u.x.array[:] = values
    dolfinx.fem.petsc.set_bc(disc.u.vector, disc.bcs)
    return disc.u.x.array[:len(disc.zero())].copy()


def _energy(mesh, disc):
    """Π(u) = ∫ Jg W_energy dX + Σ_e V_e U(Θ_e) (N mm) of the mixed formulation."""
    setup = solver.setup(mesh.points, **KW)
    n, growth, law, *fibres = ufl_arguments(setup.kinematics, disc.mesh)
    k = kinematics(disc.u, disc.theta, n, growth, law.energy_part, *fibres)
    dx = ufl.Measure("dx", domain=disc.mesh, metadata={"quadrature_degree": 2})
    form = dolfinx.fem.form(k["W"] * dx)

    def energy(u):
        disc.residual(u)                                   # loads u, updates Θ_e, V_e
        U = material.volumetric_derivatives(LAW, disc.mixed.theta)[0]
        return dolfinx.fem.assemble_scalar(form) + float(np.sum(disc.mixed.volume * U))
    return energy


def _state(rollers):
    mesh = graft_mesh(1, 1, 2)
    mech = _mixed(mesh, rollers)
    disc = mech.discretization
    disc.set_loads(1.0 + 0.3 * RNG.random(len(mesh.points)), 0.0)
    u = _dofs(disc, 0.03 * RNG.standard_normal(disc.u.x.array.shape))
    delta = _dofs(disc, RNG.standard_normal(disc.u.x.array.shape))
    return mesh, disc, u, delta


def test_mixed_residual_is_the_gradient_of_the_mean_dilatation_energy():
    mesh, disc, u, delta = _state({"z0": 2, "x0": 0})
    R, admissible = disc.residual(u)
    theta = disc.mixed.theta
    assert admissible and np.ptp(theta) > 0.1 and abs(theta.mean() - 1) > 0.05   # Θ_e ≠ 1
    energy = _energy(mesh, disc)
    errors = []
    for h in (1e-3, 1e-5):
        fd = (energy(u + h * delta) - energy(u - h * delta)) / (2 * h)
        errors.append(abs(fd - R @ delta) / abs(R @ delta))
    assert errors[1] < 1e-6 and errors[1] < 1e-3 * errors[0]       # O(h²)


def test_mixed_tangent_is_the_residuals_derivative_symmetric_with_unit_dirichlet_rows():
    _, disc, u, delta = _state({"z0": 2, "x0": 0})
    K = disc.tangent(u, FRESH)
    x, y = K.createVecRight(), K.createVecLeft()
    x.array[:] = delta
    K.mult(x, y)
    errors = []
    for h in (1e-4, 1e-6):
        fd = (disc.residual(u + h * delta)[0] - disc.residual(u - h * delta)[0]) / (2 * h)
        errors.append(np.linalg.norm(fd - y.array) / np.linalg.norm(y.array))
    assert errors[1] < 1e-8 and errors[1] < 1e-3 * errors[0]       # O(h²)
    transpose = K.copy()
    transpose.transpose()
    transpose.axpy(-1.0, K)
    assert transpose.norm() < 1e-12 * K.norm()
    dirichlet = np.concatenate([bc.dof_indices()[0] for bc in disc.bcs])
    assert len(dirichlet) > 0
    for i in dirichlet[:10]:
        columns, values = K.getRow(int(i))
        np.testing.assert_allclose(values[columns != i], 0.0, atol=0.0)
        assert values[columns == i] == [1.0]


def test_mixed_equals_the_displacement_formulation_where_J_is_uniform():
    """u = H·X with uniform growth: Θ_e = Je everywhere, so the residuals and the stress
    output agree; a non-uniform u makes them differ."""
    mesh = graft_mesh(1, 1, 2)
    H = 0.1 * RNG.standard_normal((3, 3))
    theta = np.full(len(mesh.points), 1.2)
    out = {}
    for form in ("displacement", "mixed"):
        mech = DolfinxMechanics(mesh.points, mesh.tets, mesh.boundaries, comm=MPI.COMM_SELF,
                                formulation=form, **KW)
        disc = mech.discretization
        disc.set_loads(theta, 0.0)
        u = _dofs(disc, lambda x: H @ x)
        bent = _dofs(disc, lambda x: np.stack([0.1 * x[2] ** 2, 0 * x[0], 0.05 * x[0] ** 2]))
        out[form] = (disc.residual(u)[0], disc.vertex_fields(u, ("tr_sigma",)),
                     disc.residual(bent)[0])
    (R_d, f_d, B_d), (R_m, f_m, B_m) = out["displacement"], out["mixed"]
    Je = np.linalg.det(np.eye(3) + H) / 1.2 ** 1.0                  # area growth: Jg = θ
    p = material.volumetric_derivatives(LAW, np.array([Je]))[1, 0]
    assert abs(p) > 0.5
    np.testing.assert_allclose(R_m, R_d, atol=1e-12 * np.abs(R_d).max())
    np.testing.assert_allclose(f_m["tr_sigma"], f_d["tr_sigma"], rtol=1e-10)
    assert np.abs(B_m - B_d).max() > 1e-3 * np.abs(B_d).max()


@pytest.mark.parametrize("formulation", ["displacement", "mixed"])
def test_skfem_and_dolfinx_solve_a_nearly_incompressible_block_alike(formulation):
    """Isochoric invariants and a volumetric part (K = 50 c1), P2: a block fixed at its base,
    bent by a growth gradient; the same 4-point rule on both and the same equilibrium to
    round-off (measured: 7.7e-13 and 3.8e-12 of max |u|; the Newton paths may differ: the
    scikit-fem factor is single precision)."""
    mesh = graft_mesh(1, 1, 4)
    law = laws.make_law({"energy": "c1*(I1bar - 3)", "volumetric": "K/2*log(J)^2",
                         "c1": 0.5, "K": 25.0})
    common = dict(fixed=("z0",), law=law, growth="line", direction=(0, 0, 1),
                  formulation=formulation)
    sk = SkfemMechanics(mesh.points, mesh.tets, mesh.boundaries, **common)
    dx = DolfinxMechanics(mesh.points, mesh.tets, mesh.boundaries, comm=MPI.COMM_SELF,
                          **common)
    for s in (0.02, 0.04):
        theta = 1 + s * mesh.points[:, 0] / 0.5
        assert sk.solve(theta).iterations < 30 and dx.solve(theta).iterations < 30
    us, ud = sk.vertex_fields()["u"], dx.vertex_fields()["u"]
    tip = us[mesh.points[:, 2] > 0.999].mean(axis=0)
    assert tip[0] < -0.04 and tip[2] > 0.018                   # bent towards x0, lengthened
    assert abs(tip[2] - 0.018916) < 2e-6 if formulation == "displacement" else \
        abs(tip[2] - 0.018909) < 2e-6
    assert np.abs(us - ud).max() < 1e-10 * np.abs(us).max()
    assert abs(sk.volume() - dx.volume()) < 1e-10 * sk.volume()


@pytest.mark.skipif(shutil.which("mpirun") is None and not os.environ.get("CI"),
                    reason="mpirun not found (in CI this fails instead)")
def test_two_ranks_give_the_serial_mixed_solution(tmp_path):
    """The DG0 pressures, the rank-one product BᵀDB across the rank boundary and the MUMPS
    factorization of two ranks give one process's (PARDISO) equilibrium to Newton's
    tolerance."""
    from tests.backends.dolfinx.mpi_mixed import run_case

    out = tmp_path / "mixed.npz"
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OPENBLAS_NUM_THREADS="1")
    subprocess.run(["mpirun", "-n", "2", sys.executable, str(HERE / "mpi_mixed.py"),
                    str(out)], check=True, env=env, timeout=600, capture_output=True)
    parallel = np.load(out)
    serial = run_case(MPI.COMM_SELF)
    assert set(parallel.files) == set(serial)
    assert np.abs(serial["mixed_u"]).max() > 0.04                   # it did deform
    for key, value in serial.items():
        if key != "mixed_iterations":
            scale = np.abs(value).max()
            assert np.abs(parallel[key] - value).max() <= 1e-7 * scale, key


def test_a_state_with_an_inverted_element_mean_is_inadmissible_with_finite_pressures():
    mesh = graft_mesh(1, 1, 1)
    disc = _mixed(mesh).discretization
    u = _dofs(disc, lambda x: np.stack([-2 * x[0], 0 * x[1], 0 * x[2]]))   # F = diag(-1, 1, 1)
    _, admissible = disc.residual(u)
    assert not admissible and np.all(disc.mixed.theta < 0)
    assert np.all(disc.mixed.p.x.array == 0.0)                     # U'(1) = 0, not NaN
    assert disc.residual(disc.zero())[1]




def _linear_tip_deflection(ratio, formulation, backend=DolfinxMechanics):
    """Tip deflection of the 10 × 1 × 1 mm P2 cantilever (20 × 2 × 2 hexahedra, 6 tets each;
    fixed at x = 0, a follower pressure of 1e-6 MPa on z = 0, μ = 1 MPa, K = ratio·μ) from the
    tangent at u = 0, over p L⁴ / (8 E I) of beam theory (E = 9Kμ / (3K + μ)), and the
    vertex displacements of that step."""
    points, tets, sets = _box((20, 2, 2), (10.0, 1.0, 1.0))
    law = laws.make_law({"energy": "c1*(I1bar - 3)", "volumetric": "K/2*log(J)^2",
                         "c1": 0.5, "K": ratio})
    extra = ({"comm": MPI.COMM_SELF, "linear_solver": "mumps"}
             if backend is DolfinxMechanics else {"linear_solver": "superlu"})
    mech = backend(points, tets, sets, growth="volume", law=law, fixed=("x0",),
                   pressure_surface="z0", formulation=formulation, **extra)
    mech.set_loads(np.ones(len(points)), 1e-6)
    disc = mech.discretization
    R, _ = disc.residual(disc.zero())
    du, _ = disc.direction(FRESH, disc.tangent(disc.zero(), FRESH), R, mech.newton_options)
    mech.u = du
    u = mech.vertex_fields()["u"]
    E = 9 * ratio / (3 * ratio + 1)
    return u[np.isclose(points[:, 0], 10.0), 2].mean() / (1e-6 * 10.0**4 / (8 * E / 12)), u


def test_the_mixed_cantilever_does_not_lock_on_dolfinx():
    """From K/μ = 10 to 1e4 the mixed tip deflection changes by 0.9 % and the displacement
    P2 one drops by 3.4 % (measured: mixed 1.03628, 1.02661; P2 0.97105, 0.93817 of beam
    theory, the values of the scikit-fem backend's locking study). scikit-fem's mixed step
    equals DOLFINx's to the direct solvers' round-off, which grows with K/μ (measured: 7.7e-12,
    1.4e-9, 1.9e-9, 5.3e-8 of max |u| at K/μ = 10, 1e2, 1e3, 1e4)."""
    mixed = [_linear_tip_deflection(r, "mixed")[0] for r in (10, 1e4)]
    p2 = [_linear_tip_deflection(r, "displacement")[0] for r in (10, 1e4)]
    np.testing.assert_allclose(mixed, [1.03628, 1.02661], rtol=2e-5)
    np.testing.assert_allclose(p2, [0.97105, 0.93817], rtol=2e-5)
    assert mixed[0] / mixed[1] < 1.01 and p2[0] / p2[1] > 1.03
    _, ud = _linear_tip_deflection(1e3, "mixed")
    _, us = _linear_tip_deflection(1e3, "mixed", SkfemMechanics)
    assert np.abs(us - ud).max() < 1e-8 * np.abs(us).max()


@pytest.mark.parametrize("options, message", [
    ({"element_order": 1}, "needs element_order = 2"),
    ({"law": laws.neo_hookean()}, "needs a volumetric part U\\(J\\)"),
    ({"law": laws.make_law({"energy": "c1*(I1 - 3) - 2*c1*log(J)", "volumetric": "K/2*log(J)^2",
                            "c1": 1.0, "K": 5.0})}, "must not read J"),
])
def test_the_mixed_formulation_needs_p2_and_a_volumetric_part_as_on_skfem(options, message):
    mesh = graft_mesh(1, 1, 1)
    for backend, extra in ((DolfinxMechanics, {"comm": MPI.COMM_SELF}), (SkfemMechanics, {})):
        with pytest.raises(ValueError, match=message):
            backend(mesh.points, mesh.tets, mesh.boundaries, formulation="mixed",
                    **{**KW, **options}, **extra)


SOFT_CUBE = """model = "cube.net"

[mesh]
builtin = "graft"
resolution = "coarse"

[material]
formulation = "mixed"
energy = "c1*(I1bar - 3)"
volumetric = "K/2*log(J)^2"
c1 = 0.01
K = 10.0

[growth]
tensor = "line"
direction = [0, 0, 1]
species = "G"
gain = 0.2

[boundary.rollers]
x0 = "x"
y0 = "y"
z0 = "z"
z1 = "z"

[time]
end = 1.0
dt = 0.25

[output]
folder = "runs/soft"
"""


def test_a_mixed_scene_runs_on_dolfinx_as_on_skfem(tmp_path):
    """The guide's soft cube (K = 500 μ, grown along z between rollers): the elastic volume
    change stays within 3e-4 of 1 and both backends give the same summary. Measured relative
    differences at one year: J_mean and volume 4e-12, J_min 7e-6, tr σ min 2.7e-4 (the
    displacement formulation's: 3e-10, 3e-10, 1e-7, 4.3e-4); the same equilibrium solved
    directly agrees to 2e-9, so the rest comes from the two runs' different Newton paths."""
    from netdsl.cli import main
    from netdsl.output.reader import read_run

    (tmp_path / "cube.net").write_text("species G\nparam kq = 1\nparam kd = 1\n-> G @ kq\n"
                                       "G -> @ kd\n")
    (tmp_path / "soft.toml").write_text(SOFT_CUBE)
    runs = {}
    for backend in ("dolfinx", "skfem"):
        out = tmp_path / backend
        assert main(["simulate", str(tmp_path / "soft.toml"), "--backend", backend,
                     "--out", str(out)]) == 0
        runs[backend] = read_run(out)
    last = {b: {k: v[-1] for k, v in run.summary.items()} for b, run in runs.items()}
    d, s = last["dolfinx"], last["skfem"]
    Je = runs["dolfinx"].field("Je", len(runs["dolfinx"].times) - 1)
    assert np.abs(Je - 1).max() < 3e-4 and abs(d["J_mean"] - 1.126063) < 1e-6
    assert abs(d["trsig_min"] + 0.00676) < 3e-6
    for key, rtol in (("J_mean", 1e-9), ("volume", 1e-10), ("trsig_min", 1e-3)):
        assert abs(d[key] - s[key]) <= rtol * abs(s[key]), key


def test_a_mixed_checkpoint_restores_the_element_pressures():
    """The state is the displacement alone: a new solver restored from it has the same
    stress (p_e included) and reaches the same next equilibrium (without the kept
    factorization, by another Newton path)."""
    mesh = graft_mesh(1, 1, 2)
    theta = 1 + 0.04 * mesh.points[:, 0] / 0.5
    mech, fresh = (_mixed(mesh, fixed=("z0",)) for _ in range(2))
    mech.solve(theta)
    fresh.restore(mech.state())
    a, b = mech.vertex_fields(), fresh.vertex_fields()
    assert np.abs(a["tr_sigma"]).max() > 1e-3
    np.testing.assert_array_equal(a["tr_sigma"], b["tr_sigma"])
    theta = 1 + 0.08 * mesh.points[:, 0] / 0.5
    mech.solve(theta)
    fresh.solve(theta)
    u, v = mech.vertex_fields()["u"], fresh.vertex_fields()["u"]
    assert np.abs(u - v).max() < 1e-8 * np.abs(u).max()      # Newton's tolerance (measured 1.2e-9)
