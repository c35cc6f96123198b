"""Compare linear-solver strategies for the P2 growth-mechanics Newton solve.

Meshes: the graft quarter-cube [0,0.5]x[0,0.5]x[0,1] with n x n x (1.6 n) hexes split into 6
tets (n = 10: 9,600 tets, the paper's reference mesh), and a pressurized tube octant (inner radius
0.5, outer 0.65, length 3; 4 x 25 x 40 hexes = 24,000 tets). Load: line growth along Z with
θ = 1 + (θmax − 1) q(X) (graft, q the paper's source profile), area growth with a Gaussian bump in
Z plus 0.016 MPa inner pressure (tube). Each strategy solves from u = 0 (one "large step") and
then a sequence of small increments. Run: .venv/bin/python benchmarks/mechanics_solvers.py
[--quick] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
from skfem import MeshTet

from netdsl.backends.skfem import GrowthMechanics
from netdsl.backends.skfem.linsolve import available_solvers


def box_mesh(n: tuple[int, int, int], size: tuple[float, float, float]):
    """points[nv,3], tets[ne,4], facet sets x0,x1,y0,y1,z0,z1 of a box split 6 tets per hex."""
    m = MeshTet.init_tensor(*[np.linspace(0.0, s, k + 1) for s, k in zip(size, n)])
    return m.p.T.copy(), m.t.T.copy(), _plane_sets(m, size)


def tube_mesh(nr=4, nt=25, nz=40, ri=0.5, ro=0.65, length=3.0):
    """Octant of a tube (x, y ≥ 0): facet sets inner, outer, x0, y0, z0, z1."""
    m = MeshTet.init_tensor(np.linspace(ri, ro, nr + 1), np.linspace(0, np.pi / 2, nt + 1),
                            np.linspace(0, length, nz + 1))
    r, phi, z = m.p
    p = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    f = m.facets[:, m.boundary_facets()].T
    c = m.p.T[f].mean(axis=1)
    sets = {"inner": f[np.isclose(c[:, 0], ri)], "outer": f[np.isclose(c[:, 0], ro)],
            "y0": f[np.isclose(c[:, 1], 0)], "x0": f[np.isclose(c[:, 1], np.pi / 2)],
            "z0": f[np.isclose(c[:, 2], 0)], "z1": f[np.isclose(c[:, 2], length)]}
    return p, m.t.T.copy(), sets


def _plane_sets(m, size):
    f = m.facets[:, m.boundary_facets()].T
    c = m.p.T[f].mean(axis=1)
    sets = {}
    for i, ax in enumerate("xyz"):
        sets[ax + "0"] = f[np.isclose(c[:, i], 0.0)]
        sets[ax + "1"] = f[np.isclose(c[:, i], size[i])]
    return sets


def graft_theta(points, theta_max):
    q = np.exp(-(10 / 3) * (np.abs(points[:, 0]) + np.abs(points[:, 1])) ** 2)
    return 1.0 + (theta_max - 1.0) * q * points[:, 2]


def tube_theta(points, amp):
    return 1.0 + amp * np.exp(-points[:, 2] ** 3 / 3)


def run(case, solver, reuse, mesh, steps):
    points, tets, sets = mesh
    t0 = time.perf_counter()
    if case == "tube":
        mech = GrowthMechanics(points, tets, sets, growth="area", direction=(0, 0, 1),
                               rollers={"x0": 0, "y0": 1, "z0": 2, "z1": 2},
                               pressure_surface="inner", linear_solver=solver,
                               reuse_factorization=reuse)
    else:
        mech = GrowthMechanics(points, tets, sets, growth="line",
                               rollers={"x0": 0, "y0": 1, "z0": 2}, linear_solver=solver,
                               reuse_factorization=reuse)
    setup = time.perf_counter() - t0
    rows = []
    for label, theta, pressure in steps(points):
        t0 = time.perf_counter()
        info = mech.solve(theta, pressure)
        rows.append((label, time.perf_counter() - t0, info))
    return mech, setup, rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="graft 9,600 tets only")
    ap.add_argument("--only", nargs="*", help="strategy names to run")
    args = ap.parse_args()
    strategies = [(s, False) for s in available_solvers()] + [("pardiso", True), ("amg-cg", True)]
    strategies = [s for s in strategies if s[0] in available_solvers()]
    meshes = [("graft 9.6k", "graft", box_mesh((10, 10, 16), (0.5, 0.5, 1.0)))]
    if not args.quick:
        meshes += [("graft 25.3k", "graft", box_mesh((13, 13, 25), (0.5, 0.5, 1.0))),
                   ("tube 24k", "tube", tube_mesh())]

    def graft_steps(p):
        yield "θmax 2.5 from rest", graft_theta(p, 2.5), 0.0
        for k in range(1, 4):
            yield f"+0.02 step {k}", graft_theta(p, 2.5 + 0.02 * k), 0.0

    def tube_steps(p):
        yield "p 0.016 from rest", tube_theta(p, 0.0), 0.016
        for k in range(1, 4):
            yield f"+0.01 bump {k}", tube_theta(p, 0.01 * k), 0.016

    warm = box_mesh((1, 1, 1), (1.0, 1.0, 1.0))      # compile the numba kernels outside timings
    GrowthMechanics(*warm, rollers={"x0": 0, "y0": 1, "z0": 2}, pressure_surface="x1",
                    linear_solver="superlu").solve(np.full(8, 1.1), 0.01)
    print(f"{'mesh':12s} {'dofs':>7s} {'strategy':18s} {'step':20s} {'its':>3s} {'fact':>4s} "
          f"{'asm s':>6s} {'lin s':>6s} {'total s':>7s}")
    for mname, case, mesh in meshes:
        for solver, reuse in strategies:
            name = solver + ("+reuse" if reuse else "")
            if args.only and name not in args.only:
                continue
            if solver == "superlu" and case != "graft" or (solver == "superlu" and
                                                          mesh[1].shape[0] > 10000):
                continue                       # SuperLU: ~25-50 s per factorization here
            if solver == "amg-cg" and case == "tube":
                solver = "amg-gmres"
                name = name.replace("cg", "gmres")
            try:
                mech, setup, rows = run(case, solver, reuse, mesh,
                                        tube_steps if case == "tube" else graft_steps)
            except Exception as exc:          # report and continue with the next strategy
                print(f"{mname:12s} {'':7s} {name:18s} FAILED: {exc}")
                continue
            for label, wall, info in rows:
                print(f"{mname:12s} {mech.space.ndof:7d} {name:18s} {label:20s} "
                      f"{info['iterations']:3d} {info['factorizations']:4d} "
                      f"{info['time_assembly']:6.2f} {info['time_solve']:6.2f} {wall:7.2f}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of this process: {peak:.0f} MB")


if __name__ == "__main__":
    main()
