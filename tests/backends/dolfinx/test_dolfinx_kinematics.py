"""The UFL growth kinematics (`netdsl.backends.dolfinx.kinematics`) equals its numpy definition
(`netdsl.mechanics.kinematics`, with the growth tensors of the sympy source as the scikit-fem
kernels compile them) at random points of a tube: G = Gp Fg⁻¹, Jg = det Fg / λ and the grown
unit fibres a, b, for every growth kind, with direction fields, two fibre families and a
prestretch of the natural state."""

import h5py  # noqa: F401  (before dolfinx)
import numpy as np
import pytest

pytest.importorskip("dolfinx")

import dolfinx  # noqa: E402
import ufl  # noqa: E402
from mpi4py import MPI  # noqa: E402

from netdsl.backends.dolfinx import compat  # noqa: E402
from netdsl.backends.dolfinx.kinematics import kinematics, ufl_arguments  # noqa: E402
from netdsl.mechanics import directions, material  # noqa: E402
from netdsl.mechanics.kinematics import make_kinematics  # noqa: E402
from netdsl.meshes import tube_mesh  # noqa: E402

RNG = np.random.default_rng(7)


def _field(value, key):
    return directions.parse_direction(value, key=key)


def _ufl_values(mesh, exprs: dict, ref: np.ndarray) -> dict:
    """Each UFL expression at the reference points ref [m,3] of every local cell: [M, ...]."""
    cells = np.arange(mesh.topology.index_map(3).size_local, dtype=np.int32)
    out = {}
    for name, (expr, shape) in exprs.items():
        values = dolfinx.fem.Expression(expr, ref).eval(cells)
        out[name] = np.asarray(values).reshape(-1, *shape)
    return out


def _numpy_values(kin, theta: np.ndarray, X: np.ndarray) -> dict:
    """G, Jg, a, b by the numpy definition at points X [M,3] with θ [M] there."""
    n, a0, b0, Gp = kin.natural_directions(X)
    grow = getattr(material.law_module(kin.law), f"growth_{kin.growth}")
    m = len(X)
    G, Jg, a, b = np.empty((m, 3, 3)), np.empty(m), np.empty((m, 3)), np.empty((m, 3))
    for k in range(m):
        Jg[k] = grow(theta[k], n[k], a0[k], b0[k], G[k], a[k], b[k])
    kin.prestretched(Gp, G, Jg)
    return {"G": G, "Jg": Jg, "a": a, "b": b}


@pytest.mark.parametrize("prestretch", [None, 1.25])
@pytest.mark.parametrize("growth", material.GROWTH_KINDS)
def test_ufl_kinematics_equal_the_numpy_definition_at_random_points(growth, prestretch):
    tube = tube_mesh(1, 4, 2)
    kin = make_kinematics(
        growth, _field("circumferential", "growth.direction"),
        fibres=(_field("helical:30", "material.a0"), _field("helical:-45", "material.b0")),
        prestretch=None if prestretch is None else (prestretch, _field("axial", "p")))
    mesh = compat.create_tet_mesh(MPI.COMM_SELF, tube.points, tube.tets)
    u = dolfinx.fem.Function(compat.function_space(mesh, 1, (3,)))
    theta = dolfinx.fem.Function(compat.function_space(mesh, 1))
    theta.interpolate(lambda x: 1.0 + 0.4 * np.sin(x[0] + 2 * x[1]) ** 2 + 0.1 * x[2])
    k = kinematics(u, theta, *ufl_arguments(kin, mesh))
    bary = RNG.dirichlet(np.ones(4), size=5)
    ufl_values = _ufl_values(mesh, {"X": (ufl.SpatialCoordinate(mesh), (3,)),
                                    "theta": (theta, ()), "G": (k["G"], (3, 3)),
                                    "Jg": (k["Jg"], ()), "a": (k["a"], (3,)),
                                    "b": (k["b"], (3,))}, bary[:, 1:])
    assert len(ufl_values["X"]) == 5 * len(tube.tets)
    reference = _numpy_values(kin, ufl_values["theta"], ufl_values["X"])
    assert np.ptp(reference["Jg"]) > 0.1                   # θ varies, the state is not uniform
    for name, value in reference.items():
        np.testing.assert_allclose(ufl_values[name], value, rtol=1e-12, atol=1e-13,
                                   err_msg=name)
