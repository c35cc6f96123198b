import meshio
import numpy as np
import pytest

from netdsl.meshes import (
    DEFAULT_BIAS_RATIO, TUBE_LENGTH, TUBE_R_INNER, TUBE_R_OUTER, TetMesh, builtin_mesh,
    exterior_faces, graft_levels, graft_mesh, tube_levels, tube_mesh,
)

GRAFT_TETS = [120, 324, 672, 1200, 9600, 32400]
TUBE_TETS = [450, 1920, 5400, 8100, 24000, 52500]
BIASES = [None, "center"]


def tri_areas(points, tris):
    p = points[tris]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def tri_normals(points, tris):
    p = points[tris]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n / np.linalg.norm(n, axis=1)[:, None]


@pytest.fixture(scope="module")
def ref_graft():
    return builtin_mesh("graft", "reference")


@pytest.fixture(scope="module")
def ref_tube():
    return builtin_mesh("tube", "reference")


def test_reference_counts(ref_graft, ref_tube):
    assert (ref_graft.num_tets, ref_graft.num_vertices) == (9600, 2057)
    assert (ref_tube.num_tets, ref_tube.num_vertices) == (24000, 5330)
    assert ref_graft.kind == "graft" and ref_tube.kind == "tube"
    assert ref_graft.points.dtype == np.float64 and ref_graft.tets.dtype == np.int64


@pytest.mark.parametrize("level", range(1, 7))
def test_level_counts(level):
    nx, ny, nz = graft_levels[level - 1]
    g = builtin_mesh("graft", level)
    assert g.num_tets == GRAFT_TETS[level - 1]
    assert g.num_vertices == (nx + 1) * (ny + 1) * (nz + 1)
    nr, nc, na = tube_levels[level - 1]
    t = builtin_mesh("tube", level)
    assert t.num_tets == TUBE_TETS[level - 1]
    assert t.num_vertices == (nr + 1) * (nc + 1) * (na + 1)
    assert nr <= 2 or level > 2  # 1-2 elements through the wall on the coarsest tube meshes


def test_named_resolutions():
    assert builtin_mesh("graft", "coarse").num_tets == 120
    assert builtin_mesh("tube", "coarse").num_tets == 450
    assert builtin_mesh("graft", "fine").num_tets == 32400
    assert builtin_mesh("tube", "fine").num_tets == 52500
    for bad in ("huge", 0, 7, 2.0):
        with pytest.raises(ValueError):
            builtin_mesh("graft", bad)
    with pytest.raises(ValueError):
        graft_mesh(2, 2, 2, bias="edge")


@pytest.mark.parametrize("bias", BIASES)
def test_graft_volume_and_orientation(bias):
    m = graft_mesh(4, 4, 7, bias=bias)
    assert m.tet_volumes().min() > 0
    assert m.volume() == pytest.approx(0.25, rel=1e-13, abs=0)
    assert m.lumped_vertex_volumes().sum() == pytest.approx(0.25, rel=1e-13)


@pytest.mark.parametrize("bias", BIASES)
@pytest.mark.parametrize("nr, nc, na", [(1, 5, 15), (4, 25, 40)])
def test_tube_volume(bias, nr, nc, na):
    m = tube_mesh(nr, nc, na, bias=bias)
    assert m.tet_volumes().min() > 0
    # Straight chords between vertices on the circles: exact volume of the polygonal annulus.
    phi = 0.5 * np.pi / nc
    polygonal = TUBE_LENGTH * nc * 0.5 * np.sin(phi) * (TUBE_R_OUTER**2 - TUBE_R_INNER**2)
    assert m.volume() == pytest.approx(polygonal, rel=1e-12)
    analytic = np.pi / 4 * (TUBE_R_OUTER**2 - TUBE_R_INNER**2) * TUBE_LENGTH
    # 1 - sin(phi)/phi <= phi^2/6
    assert 0 < analytic - m.volume() <= analytic * phi**2 / 6


def test_orientation_fixed_on_construction():
    g = graft_mesh(2, 2, 2)
    flipped = g.tets[:, [0, 2, 1, 3]]
    assert TetMesh(g.points, flipped).tet_volumes().min() > 0
    with pytest.raises(ValueError):
        TetMesh(g.points, np.array([[0, 0, 1, 2]]))


@pytest.mark.parametrize("mesh", [graft_mesh(3, 3, 6, "center"), tube_mesh(2, 6, 10, "center")])
def test_conforming(mesh):
    """Every face is shared by at most two tets, with opposite orientations, and faces used
    once are exactly the named boundary triangles."""
    faces = mesh.tets[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3)
    order = np.argsort(faces, axis=1)
    key = np.take_along_axis(faces, order, axis=1)
    # parity of the sorting permutation = orientation of the face relative to its sorted form
    parity = np.where(np.linalg.det(np.eye(3)[order]) > 0, 1, -1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    assert counts.max() == 2
    assert np.all(np.bincount(inv, weights=parity)[counts == 2] == 0)
    boundary = np.concatenate(list(mesh.boundaries.values()))
    assert len(boundary) == np.sum(counts == 1)
    assert len(np.unique(np.sort(boundary, axis=1), axis=0)) == len(boundary)  # disjoint sets


def test_graft_boundaries(ref_graft):
    m, p = ref_graft, ref_graft.points
    assert m.boundary_names() == ["x0", "x1", "y0", "y1", "z0", "z1"]
    spec = {"x0": (0, 0.0, 0.5), "x1": (0, 0.5, 0.5), "y0": (1, 0.0, 0.5),
            "y1": (1, 0.5, 0.5), "z0": (2, 0.0, 0.25), "z1": (2, 1.0, 0.25)}
    for name, (axis, value, area) in spec.items():
        tris = m.boundaries[name]
        assert np.all(p[tris, axis] == value), name
        assert tri_areas(p, tris).sum() == pytest.approx(area, rel=1e-12), name
        outward = np.zeros(3)
        outward[axis] = 1.0 if value > 0 else -1.0
        assert np.allclose(tri_normals(p, tris), outward), name


def test_tube_boundaries(ref_tube):
    m, p = ref_tube, ref_tube.points
    nc = 25
    assert m.boundary_names() == ["inner", "outer", "x0", "y0", "z0", "z3"]
    r = np.hypot(p[:, 0], p[:, 1])
    chord = 2 * np.sin(0.25 * np.pi / nc)
    ring = nc * 0.5 * np.sin(0.5 * np.pi / nc) * (TUBE_R_OUTER**2 - TUBE_R_INNER**2)
    wall = (TUBE_R_OUTER - TUBE_R_INNER) * TUBE_LENGTH
    checks = {
        "inner": (np.abs(r - TUBE_R_INNER) < 1e-14, nc * chord * TUBE_R_INNER * TUBE_LENGTH),
        "outer": (np.abs(r - TUBE_R_OUTER) < 1e-14, nc * chord * TUBE_R_OUTER * TUBE_LENGTH),
        "x0": (p[:, 0] == 0.0, wall), "y0": (p[:, 1] == 0.0, wall),
        "z0": (p[:, 2] == 0.0, ring), "z3": (p[:, 2] == TUBE_LENGTH, ring),
    }
    for name, (on_surface, area) in checks.items():
        tris = m.boundaries[name]
        assert on_surface[tris].all(), name
        assert tri_areas(p, tris).sum() == pytest.approx(area, rel=1e-12), name
    # outward normals
    centroid = p[m.boundaries["outer"]].mean(axis=1)
    radial = np.column_stack([centroid[:, :2], np.zeros(len(centroid))])
    assert np.all(np.einsum("ij,ij->i", tri_normals(p, m.boundaries["outer"]), radial) > 0)
    assert np.allclose(tri_normals(p, m.boundaries["x0"]), [-1, 0, 0])
    assert np.allclose(tri_normals(p, m.boundaries["z3"]), [0, 0, 1])


def cell_sizes(coords):
    return np.diff(np.unique(coords))


def test_graft_grading():
    uniform, graded = graft_mesh(10, 10, 16), graft_mesh(10, 10, 16, bias="center")
    for axis in (0, 1):
        h = cell_sizes(graded.points[:, axis])
        assert np.all(np.diff(h) > 0)  # finest at the axis x = y = 0
        assert h[-1] / h[0] == pytest.approx(DEFAULT_BIAS_RATIO)
    hz = cell_sizes(graded.points[:, 2])
    assert np.all(np.diff(hz) < 0)  # finest at the top z = 1
    assert hz[0] / hz[-1] == pytest.approx(DEFAULT_BIAS_RATIO)

    def near_axis_top(m):
        p = m.points
        return np.sum((p[:, 0] < 0.1) & (p[:, 1] < 0.1) & (p[:, 2] > 0.8))

    assert near_axis_top(graded) > 2 * near_axis_top(uniform)
    h = cell_sizes(graft_mesh(4, 4, 4, bias="center", ratio=5.0).points[:, 0])
    assert h[-1] / h[0] == pytest.approx(5.0)


def test_tube_grading():
    uniform, graded = tube_mesh(4, 25, 40), tube_mesh(4, 25, 40, bias="center")
    hz = cell_sizes(graded.points[:, 2])
    assert np.all(np.diff(hz) > 0) and hz[-1] / hz[0] == pytest.approx(DEFAULT_BIAS_RATIO)
    assert np.sum(graded.points[:, 2] < 0.5) > 1.5 * np.sum(uniform.points[:, 2] < 0.5)
    assert np.allclose(cell_sizes(uniform.points[:, 2]), TUBE_LENGTH / 40)


def test_from_file_auto_names(tmp_path):
    g = graft_mesh(3, 3, 4, bias="center")
    path = tmp_path / "g.vtu"
    meshio.write(path, meshio.Mesh(g.points, [("tetra", g.tets[:, [0, 2, 1, 3]])]))
    m = TetMesh.from_file(path)
    assert m.kind == "file" and m.tet_volumes().min() > 0
    assert m.volume() == pytest.approx(0.25, rel=1e-12)
    assert m.boundary_names() == g.boundary_names()
    for name in g.boundary_names():
        assert tri_areas(m.points, m.boundaries[name]).sum() == pytest.approx(
            tri_areas(g.points, g.boundaries[name]).sum())
    t = tube_mesh(1, 4, 3)
    meshio.write(tmp_path / "t.vtu", meshio.Mesh(t.points, [("tetra", t.tets)]))
    mt = TetMesh.from_file(tmp_path / "t.vtu")
    assert mt.boundary_names() == ["other", "x0", "y0", "z0", "z1"]
    assert len(np.concatenate(list(mt.boundaries.values()))) == len(exterior_faces(t.tets))


def test_from_file_gmsh_physical_tags(tmp_path):
    g = graft_mesh(2, 2, 3)
    top, bottom = g.boundaries["z1"], g.boundaries["z0"]
    tris = np.concatenate([top[:, ::-1], bottom])  # inward-ordered top gets re-oriented
    tags = np.r_[np.full(len(top), 7), np.full(len(bottom), 3)]
    mesh = meshio.Mesh(
        g.points, [("tetra", g.tets), ("triangle", tris)],
        cell_data={"gmsh:physical": [np.full(g.num_tets, 1), tags],
                   "gmsh:geometrical": [np.full(g.num_tets, 1), tags]},
        field_data={"top": np.array([7, 2]), "volume": np.array([1, 3])},
    )
    path = tmp_path / "g.msh"
    meshio.write(path, mesh, file_format="gmsh22", binary=False)
    m = TetMesh.from_file(path)
    assert m.boundary_names() == ["tag_3", "top"]
    assert np.allclose(tri_normals(m.points, m.boundaries["top"]), [0, 0, 1])
    assert len(m.boundaries["tag_3"]) == len(bottom)
