"""Diffusion on P1 with lumped mass: conservation, positivity, spreading rate."""

import numpy as np

from netdsl.backends.skfem.diffusion import Diffusion
from netdsl.meshes import graft_mesh


def test_mass_is_conserved_and_positivity_kept():
    mesh = graft_mesh(4, 4, 7)
    op = Diffusion(mesh.points, mesh.tets, np.array([1e-2, 1e-6]))
    c = np.zeros((mesh.num_vertices, 2))
    c[np.argmin(np.linalg.norm(mesh.points - [0.25, 0.25, 0.5], axis=1))] = 1.0
    total = op.total(c)
    for _ in range(10):
        c = op.step(c, 0.1)
    assert np.allclose(op.total(c), total, rtol=1e-12, atol=0)
    assert c.min() >= -1e-14


def test_a_profile_along_z_decays_at_the_analytic_rate():
    mesh = graft_mesh(2, 2, 40)
    D, dt, n = 1e-3, 0.5, 40
    op = Diffusion(mesh.points, mesh.tets, np.array([D]))
    c = np.cos(np.pi * mesh.points[:, 2])[:, None]
    for _ in range(n):
        c = op.step(c, dt)
    # backward Euler on the cos(pi z) mode (zero-flux ends): amplitude (1 + dt D pi^2)^-n
    expected = (1 + dt * D * np.pi**2) ** (-n)
    amplitude = c[:, 0] @ np.cos(np.pi * mesh.points[:, 2]) / \
        (np.cos(np.pi * mesh.points[:, 2]) @ np.cos(np.pi * mesh.points[:, 2]))
    assert abs(amplitude - expected) < 2e-3 * expected
