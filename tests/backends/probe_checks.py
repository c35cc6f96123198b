"""Shared by both backends' probe tests: an affine displacement and an affine theta are
interpolated exactly at any point inside (P1 and P2), and the probe's stress is the law's
Cauchy stress at that F and theta."""

import numpy as np

from netdsl.backend import MechanicsSettings
from netdsl.mechanics.material import cauchy, law_stress
from netdsl.meshes import box_mesh
from netdsl.output.probes import PROBE_COLUMNS, Probes

A = np.array([[0.10, 0.02, -0.03], [0.01, -0.05, 0.04], [0.02, 0.03, 0.08]])
C = np.array([0.01, -0.02, 0.03])                  # mm
POINTS = {"a": (0.3, 1.1, 0.45), "b": (0.9, 0.2, 0.7), "corner": (1.0, 2.0, 1.0)}
SETTINGS = MechanicsSettings(growth="line", direction=(0.0, 0.0, 1.0), c1=0.8, K=3.0,
                             rollers={"xmin": 0, "ymin": 1, "zmin": 2})
MESH = box_mesh(2, 3, 2, size=(1.0, 2.0, 1.0))


def theta_of(X):
    """An affine growth stretch of the reference coordinates [.., 3]."""
    return 1.0 + 0.2 * X[..., 0] + 0.1 * X[..., 2]


def displacement(X):
    return X @ A.T + C


def check_affine_probes(make_mechanics) -> None:
    """`make_mechanics(mesh, settings, order)` gives a backend MechanicsSolver whose state is
    the affine `displacement` and θ = `theta_of` at the vertices."""
    X = np.array(list(POINTS.values()))
    law = Probes(POINTS, SETTINGS).kinematics.law
    for order in (1, 2):
        mech = make_mechanics(MESH, SETTINGS, order)
        at = mech.at_points(X)
        np.testing.assert_allclose(at["u"], displacement(X), atol=1e-14)
        np.testing.assert_allclose(at["F"], np.broadcast_to(np.eye(3) + A, (3, 3, 3)),
                                   atol=1e-13)
        np.testing.assert_allclose(at["theta"], theta_of(X), atol=1e-14)
        rows = Probes(POINTS, SETTINGS).rows(0.5, mech)
        assert [r["probe"] for r in rows] == list(POINTS) and list(rows[0]) == PROBE_COLUMNS
        for row, x in zip(rows, X):
            P, _ = law_stress(law, np.eye(3) + A, theta=theta_of(x), n=(0, 0, 1),
                              growth="line")
            s = cauchy(np.eye(3) + A, P)
            got = [row[f"sigma_{c}"] for c in ("xx", "yy", "zz", "yz", "xz", "xy")]
            expected = [s[0, 0], s[1, 1], s[2, 2], s[1, 2], s[0, 2], s[0, 1]]
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
            E = 0.5 * ((np.eye(3) + A).T @ (np.eye(3) + A) - np.eye(3))
            np.testing.assert_allclose([row[f"E_{c}"] for c in ("xx", "yz", "xy")],
                                       [E[0, 0], E[1, 2], E[0, 1]], atol=1e-14)
        assert abs(rows[0]["sigma_xx"]) > 0.1                   # a real stress is compared
