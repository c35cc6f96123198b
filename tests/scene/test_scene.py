"""Scene loading: validation errors name the key; overrides; the plan says what is on."""

import pytest

from netdsl.errors import SceneError
from netdsl.scene.plan import make_plan
from netdsl.scene.schema import load_scene

GRAFT = """
model = "{model}"
[mesh]
builtin = "graft"
resolution = "coarse"
[growth]
tensor = "line"
species = "C"
[boundary.rollers]
x0 = "x"
y0 = "y"
z0 = "z"
[time]
end = 1.0
dt = 0.1
output_every = 0.5
"""


@pytest.fixture
def scene_file(tmp_path):
    def write(text=GRAFT, **fmt):
        path = tmp_path / "scene.toml"
        path.write_text(text.format(model=str(__import__("pathlib").Path("models/graft.net")
                                              .resolve()), **fmt))
        return path
    return write


def test_valid_scene_and_plan(scene_file):
    plan = make_plan(load_scene(scene_file()))
    assert plan.coupling == "one-way" and not plan.mechanics_every_step
    assert plan.nodal == ["A", "B", "C"] and plan.diffusing == []
    assert plan.output_steps == [0, 5, 10]
    assert "nodal ODE species (D = 0, no assembly): A, B, C" in plan.describe()


def test_overrides_switch_effects(scene_file):
    plan = make_plan(load_scene(scene_file(), {"Dc": "1e-8", "a_amp": "10"}))
    assert plan.diffusing == ["A", "B", "C"] and plan.coupling == "two-way"
    assert plan.mechanics_every_step


def test_growth_type_is_the_older_spelling_of_growth_tensor(scene_file):
    old = load_scene(scene_file(GRAFT.replace('tensor = "line"', 'type = "area"')))
    assert old["growth.tensor"] == "area" and "type" not in old["growth"]
    new = load_scene(scene_file(GRAFT.replace('tensor = "line"', 'tensor = "area"')))
    assert old.data == new.data
    assert make_plan(old).mechanics.growth == "area"
    moved = load_scene(scene_file(GRAFT.replace('tensor = "line"', "")),
                       {"growth.type": '"volume"'})
    assert moved["growth.tensor"] == "volume"


@pytest.mark.parametrize("edit, key", [
    (lambda s: s + "\n[extra]\nx = 1\n", "extra"),
    (lambda s: s.replace('tensor = "line"', 'tensor = "sideways"'), "growth.tensor"),
    (lambda s: s.replace('tensor = "line"', "tensor = 3"), "growth.tensor"),
    (lambda s: s.replace('tensor = "line"', 'type = "sideways"'), "growth.type"),
    (lambda s: s.replace('tensor = "line"', "type = 3"), "growth.type"),
    (lambda s: s.replace('tensor = "line"', 'tensor = "line"\ntype = "line"'), "growth.type"),
    (lambda s: s.replace('tensor = "line"\n', ""), "growth.tensor"),
    (lambda s: s.replace('species = "C"', 'species = "Q"'), "growth.species"),
    (lambda s: s.replace('x0 = "x"', 'top = "x"'), "boundary.rollers.top"),
    (lambda s: s.replace('x0 = "x"', 'x0 = "w"'), "boundary.rollers.x0"),
    (lambda s: s.replace("dt = 0.1", "dt = -1"), "time.dt"),
    (lambda s: s.replace("output_every = 0.5", "output_every = 0.25"), "time.output_every"),
    (lambda s: s.replace('resolution = "coarse"', 'resolution = "huge"'), "mesh.resolution"),
    (lambda s: s.replace('[mesh]\nbuiltin = "graft"', '[mesh]'), "mesh"),
    (lambda s: s.replace("end = 1.0\n", ""), "time.end"),
    (lambda s: s.replace('model = "', 'model = "nope/'), "model"),
    (lambda s: s + '\n[parameters]\nbogus = 1\n', None),
    (lambda s: s.replace('[mesh]\n', '[mesh]\nelement_order = 3\n'), "mesh.element_order"),
    (lambda s: s + '\n[coupling]\nrelaxation = "magic"\n', "coupling.relaxation"),
    (lambda s: s.replace("end = 1.0\n", "end = 1.0\nrtol = 1e-3\n")
     + '\n[coupling]\nrelaxation = "none"\n', "coupling.relaxation"),   # TR-BDF2 has none
])
def test_bad_scenes_name_the_key(scene_file, edit, key):
    from netdsl.errors import NetdslError
    path = scene_file(edit(GRAFT))
    with pytest.raises(NetdslError) as info:
        make_plan(load_scene(path))
    if key is not None:
        assert isinstance(info.value, SceneError) and info.value.key == key
        assert f"[{key}]" in str(info.value)
    else:
        assert "bogus" in str(info.value)


def test_broken_toml_is_reported(scene_file):
    path = scene_file("model = \n")
    with pytest.raises(SceneError, match="invalid TOML"):
        load_scene(path)


def test_paper_scenes_load():
    import glob
    for path in sorted(glob.glob("models/*_case*.toml")):
        scene = load_scene(path, {"mesh.resolution": '"coarse"'})
        plan = make_plan(scene)
        two_way = "case2" in path or "graft_case4" in path
        assert plan.coupling == ("two-way" if two_way else "one-way"), path


# ----------------------------------------------------------------------------- issue 11

@pytest.mark.parametrize("rollers, free", [
    ("", ["translation along x", "rotation about z"]),
    ('x0 = "x"\ny0 = "y"', ["translation along z"]),
    ('z0 = "z"', ["translation along x", "translation along y", "rotation about z"]),
])
def test_unconstrained_body_is_named_before_any_solve(scene_file, rollers, free):
    text = GRAFT.replace('x0 = "x"\ny0 = "y"\nz0 = "z"', rollers)
    text += '[boundary.pressure]\nsurface = "z1"\nvalue = 0.01\n'
    with pytest.raises(SceneError, match="not fully constrained") as info:
        make_plan(load_scene(scene_file(text)))
    assert info.value.key == "boundary.rollers"
    for motion in free:
        assert motion in str(info.value)


def test_fixed_surface_constrains_everything(scene_file):
    text = GRAFT.replace('x0 = "x"\ny0 = "y"\nz0 = "z"', "").replace(
        "[boundary.rollers]", '[boundary]\nfixed = ["z0"]\n[boundary.rollers]')
    assert make_plan(load_scene(scene_file(text))).mechanics is not None


def test_free_rigid_modes_of_the_paper_scenes():
    from pathlib import Path

    from netdsl.scene.plan import free_rigid_modes
    for path in sorted(Path("models").glob("*.toml")):
        plan = make_plan(load_scene(path, {"mesh.resolution": '"coarse"'}))
        m = plan.mechanics
        assert free_rigid_modes(plan.mesh, m.rollers, m.fixed) == [], path


@pytest.mark.parametrize("key, value", [("resolution", '"coarse"'), ("divisions", "[2, 2, 2]"),
                                        ("bias", '"center"')])
def test_builtin_only_keys_with_a_file_mesh_are_errors(tmp_path, scene_file, key, value):
    from netdsl.meshes import graft_mesh
    import meshio
    mesh = graft_mesh(2, 2, 2)
    meshio.write(tmp_path / "m.vtu", meshio.Mesh(mesh.points, [("tetra", mesh.tets)]))
    text = GRAFT.replace('builtin = "graft"\nresolution = "coarse"', f'file = "m.vtu"\n{key} = {value}')
    with pytest.raises(SceneError, match="built-in meshes only") as info:
        load_scene(scene_file(text))
    assert info.value.key == f"mesh.{key}"
    text = GRAFT.replace('builtin = "graft"\nresolution = "coarse"', 'file = "m.vtu"')
    with pytest.raises(SceneError, match=r"set by --resolution"):
        load_scene(scene_file(text), {"mesh.resolution": '"fine"'})


def test_readme_scene_reference_is_the_schema():
    """README.md's "Scene reference" is reference_markdown(); after changing SCHEMA run
    python -c "from netdsl.scene.schema import write_reference; write_reference()"."""
    from pathlib import Path

    from netdsl.scene.schema import REFERENCE_BEGIN, REFERENCE_END, SCHEMA, reference_markdown
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    assert "## Scene reference" in readme
    body = readme.split(REFERENCE_BEGIN, 1)[1].split(REFERENCE_END, 1)[0]
    assert body.strip() == reference_markdown().strip(), (
        "README.md's scene reference differs from SCHEMA: run python -c \"from "
        "netdsl.scene.schema import write_reference; write_reference()\"")

    def keys(schema, prefix=""):
        for k, v in schema.items():
            yield from keys(v, prefix + k + ".") if isinstance(v, dict) else [(prefix + k, v)]
    for dotted, spec in keys(SCHEMA):
        assert spec.doc, f"{dotted} has no description"
        assert f"`{dotted.replace('*', 'NAME')}`" in body


def test_the_plan_names_a_field_growth_direction_and_the_prestretch():
    text = make_plan(load_scene("models/artery_hgo.toml",
                                {"mesh.resolution": '"coarse"'})).describe()
    assert "area growth along (X/sqrt(X^2 + Y^2), Y/sqrt(X^2 + Y^2), 0)" in text
    assert "prestretch 1.3 along (0, 0, 1)" in text
