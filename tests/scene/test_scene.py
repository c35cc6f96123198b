"""Scene loading: validation errors name the key; overrides; the plan says what is on."""

import re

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
    # no time.scheme: TR-BDF2 with error control at rtol 1e-3, one output index per output time
    assert plan.scheme == "trbdf2" and plan.rtol == 1e-3
    assert plan.output_steps == [0, 1, 2]
    assert "nodal ODE species (D = 0, no assembly): A, B, C" in plan.describe()


def test_overrides_switch_effects(scene_file):
    plan = make_plan(load_scene(scene_file(), {"Dc": "1e-8", "a_amp": "10"}))
    assert plan.diffusing == ["A", "B", "C"] and plan.coupling == "two-way"
    assert plan.mechanics_every_step


def test_growth_type_is_no_longer_read(scene_file):
    """growth.type, the older spelling of growth.tensor, was removed (CHANGELOG.md)."""
    with pytest.raises(SceneError, match=r"unknown key \(keys of \[growth\]: tensor") as info:
        load_scene(scene_file(GRAFT.replace('tensor = "line"', 'tensor = "line"\ntype = "area"')))
    assert info.value.key == "growth.type"
    with pytest.raises(SceneError) as info:
        load_scene(scene_file(), {"growth.type": '"volume"'})
    assert info.value.key == "growth.type"


@pytest.mark.parametrize("edit, key", [
    (lambda s: s + "\n[extra]\nx = 1\n", "extra"),
    (lambda s: s.replace('tensor = "line"', 'tensor = "sideways"'), "growth.tensor"),
    (lambda s: s.replace('tensor = "line"', "tensor = 3"), "growth.tensor"),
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
    (lambda s: s.replace("end = 1.0\n", 'end = 1.0\nscheme = "bogus"\n'), "time.scheme"),
    (lambda s: s.replace("end = 1.0\n", 'end = 1.0\nscheme = "euler"\nrtol = 1e-3\n'),
     "time.rtol"),
    (lambda s: s.replace("end = 1.0\n", "end = 1.0\nrtol = 1.5\n"), "time.rtol"),
    (lambda s: s.replace("end = 1.0", "end = 1.05"), "time.end"),
    (lambda s: s.replace('x0 = "x"', 'x9 = "x"'), "boundary.rollers.x9"),
    (lambda s: s + '[boundary.pressure]\nsurface = "top"\nvalue = 0.01\n',
     "boundary.pressure.surface"),
    (lambda s: s.replace('species = "C"', 'species = "C"\nlaw = "1 - theta"')
     .replace("end = 1.0\n", "end = 1.0\nscheme = \"trbdf2\"\n"), "growth.law"),
    (lambda s: s.replace('species = "C"', 'species = "C"\ndirection = "sideways"'),
     "growth.direction"),
    (lambda s: s + '[material]\nmodel = "holzapfel-gasser-ogden"\n', "material.a0"),
    (lambda s: s + '[material]\nenergy = "c1*(I1 - 3) + kk*(J - 1)"\n', "material.energy"),
    (lambda s: s + '[material]\nc1 = -1\n', "material.c1"),
    (lambda s: s.replace('builtin = "graft"', 'builtin = "cube"'), "mesh.builtin"),
    (lambda s: s.replace('resolution = "coarse"', "divisions = [2, 0, 2]"), "mesh.divisions"),
    (lambda s: s + "[solver]\nmax_cuts = 31\n", "solver.max_cuts"),
    (lambda s: s.replace('species = "C"', 'species = "C"\ntheta_a = 1'), "growth.theta_a"),
    (lambda s: s.replace('resolution = "coarse"', 'resolution = "coarse"\nbias_ratio = 5'),
     "mesh.bias_ratio"),                                  # without bias = "center"
    (lambda s: s + '[material]\na0 = "axial"\n', "material.a0"),       # neo-Hookean: no I4
    (lambda s: s + '[material]\nprestretch_direction = "axial"\n',
     "material.prestretch_direction"),                   # prestretch 1: not read
])
def test_bad_scenes_name_the_key(scene_file, edit, key):
    """Every one of these fails in load_scene, before any mesh is built."""
    from netdsl.errors import NetdslError
    path = scene_file(edit(GRAFT))
    with pytest.raises(NetdslError) as info:
        load_scene(path)
    if key is not None:
        assert isinstance(info.value, SceneError) and info.value.key == key, str(info.value)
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
    text = GRAFT.replace('builtin = "graft"\nresolution = "coarse"',
                         f'file = "m.vtu"\n{key} = {value}')
    with pytest.raises(SceneError, match="built-in meshes only") as info:
        load_scene(scene_file(text))
    assert info.value.key == f"mesh.{key}"
    text = GRAFT.replace('builtin = "graft"\nresolution = "coarse"', 'file = "m.vtu"')
    with pytest.raises(SceneError, match=r"set by --resolution"):
        load_scene(scene_file(text), {"mesh.resolution": '"fine"'})


def test_a_file_mesh_s_surfaces_are_checked_once_it_is_read(tmp_path, scene_file):
    from netdsl.meshes import graft_mesh
    import meshio
    mesh = graft_mesh(2, 2, 2)
    cells = [("tetra", mesh.tets), ("triangle", mesh.boundaries["z0"])]
    meshio.write(tmp_path / "m.vtu", meshio.Mesh(mesh.points, cells))
    text = GRAFT.replace('builtin = "graft"\nresolution = "coarse"', 'file = "m.vtu"')
    scene = load_scene(scene_file(text.replace('x0 = "x"', 'top = "x"')))
    with pytest.raises(SceneError, match="no boundary named 'top' on the mesh m.vtu") as info:
        make_plan(scene)
    assert info.value.key == "boundary.rollers.top"


def test_scene_reference_is_current():
    """docs/reference/scenes.md is netdsl.scene.reference.markdown(); after changing the
    schema run python scripts/scene_reference.py."""
    from pathlib import Path

    from netdsl.scene.check import walk
    from netdsl.scene.reference import markdown
    from netdsl.scene.schema import SCHEMA
    committed = (Path(__file__).resolve().parents[2] / "docs" / "reference" / "scenes.md")
    assert committed.read_text(encoding="utf-8") == markdown(), (
        "docs/reference/scenes.md is stale: run python scripts/scene_reference.py")
    for dotted, spec in walk(SCHEMA):
        assert spec is None or spec.doc, f"{dotted} has no description"
        assert f"`{dotted}`" in markdown() or f"[{dotted}]" in markdown()


def test_builtin_surfaces_are_the_meshes():
    from netdsl.meshes import builtin_mesh
    from netdsl.scene.schema import BUILTIN_SURFACES
    for kind, names in BUILTIN_SURFACES.items():
        assert sorted(names) == builtin_mesh(kind, "coarse").boundary_names(), kind


def test_the_plan_names_a_field_growth_direction_and_the_prestretch():
    text = make_plan(load_scene("models/artery_hgo.toml",
                                {"mesh.resolution": '"coarse"'})).describe()
    assert "area growth along (X/sqrt(X^2 + Y^2), Y/sqrt(X^2 + Y^2), 0)" in text
    assert "prestretch 1.3 along (0, 0, 1)" in text


# ----------------------------------------------------------------------------- issue 29.1

@pytest.mark.parametrize("edit, settings, key, suggested", [
    (lambda s: s.replace('species = "C"', 'species = "C"\ngian = 6.5'), {}, "growth.gian",
     "growth.gain"),
    (lambda s: s.replace('species = "C"', 'species = "C"\nain = 6.5'), {}, "growth.ain",
     "growth.gain"),
    (lambda s: s.replace('species = "C"', 'species = "C"\ng3ain = 6.5'), {}, "growth.g3ain",
     "growth.gain"),
    (lambda s: s.replace('species = "C"', 'species = "C"\ntensr = "line"'), {},
     "growth.tensr", "growth.tensor"),
    (lambda s: s + "[material]\nprestetch = 1.2\n", {}, "material.prestetch",
     "material.prestretch"),
    (lambda s: s + '[material]\nmodel = "holzapfel-gasser-ogden"\na0 = "axial"\nkapp = 0.1\n',
     {}, "material.kapp", "material.kappa"),
    (lambda s: s + "[parameters]\na_mp = 1\n", {}, "parameters.a_mp", "a_amp"),
    (lambda s: s + "[tmie]\nend = 1\n", {}, "tmie", "time"),
    (lambda s: s, {"growth.gian": "2"}, "growth.gian", "growth.gain"),
    (lambda s: s, {"gain": "3"}, "parameters.gain", "growth.gain"),
    (lambda s: s, {"a_mp": "3"}, "parameters.a_mp", "a_amp"),
    (lambda s: s.replace('species = "C"', 'species = "C"\nlaw = "(1 - theta)/tau"\ntau = 2\n'
                         'tua = 3'), {}, "growth.tua", "growth.tau"),
    (lambda s: s.replace('species = "C"', 'species = "C"\nlaw = "(1 - theta)/tau"\ntau = 2\n'
                         'gain = 3'), {}, "growth.gain", "growth.law"),
    (lambda s: s + '[material]\nenergy = "c1*(I1 - 3) - 2*c1*log(J) + K/2*log(J)^2"\nc2 = 1\n',
     {}, "material.c2", "does not read"),
])
def test_names_that_nothing_reads_are_errors_with_a_suggestion(scene_file, edit, settings,
                                                                key, suggested):
    with pytest.raises(SceneError) as info:
        load_scene(scene_file(edit(GRAFT)), settings)
    assert info.value.key == key, str(info.value)
    assert suggested in str(info.value) and "\n" not in str(info.value)


def test_names_that_a_law_or_energy_reads_are_accepted(scene_file):
    law = load_scene(scene_file(GRAFT.replace(
        'species = "C"', 'species = "C"\nlaw = "(1 - theta)/tau"\ntau = 2\nk_max = 3')
        .replace("k_max = 3", "")))
    assert law["growth.tau"] == 2
    energy = load_scene(scene_file(GRAFT + '[material]\nenergy = "c1*(I1 - 3) - 2*c1*log(J) + '
                                           'K/2*log(J)^2 + kk*(I1 - 3)^2"\nkk = 0.5\n'))
    assert energy["material.kk"] == 0.5
    hgo = load_scene(scene_file(GRAFT + '[material]\nmodel = "holzapfel-gasser-ogden"\n'
                                        'a0 = "helical:29"\nkappa = 0.1\n'))
    assert hgo["material.kappa"] == 0.1


@pytest.mark.parametrize("edit, settings, key, how", [
    (lambda s: s, {"kdA": "-1"}, None, "--set kdA=-1: the model refuses this value: "),
    (lambda s: s, {"parameters.kdA": "-1"}, None,
     "--set parameters.kdA=-1: the model refuses this value: "),
    (lambda s: s + "[parameters]\nkdA = -1\n", {}, "parameters.kdA",
     "the model refuses this value (-1, from the scene's [parameters]): "),
])
def test_a_parameter_value_the_model_refuses_names_where_it_was_set(scene_file, edit, settings,
                                                                    key, how):
    """Checked in load_scene for a scene with mechanics too (before any mesh): the key or
    --set, the .net line that refuses the value and the line that declares the parameter."""
    with pytest.raises(SceneError) as info:
        load_scene(scene_file(edit(GRAFT)), settings)
    assert info.value.key == key and "\n" not in str(info.value)
    assert str(info.value).split(": error: ")[1] == (
        f"{how}negative rate constant (kdA = -1) at graft.net:31 (A -> @ kdA); kdA is "
        "declared at graft.net:13 (param kdA = 1); hint: rate constants must be >= 0; write "
        "the reverse reaction instead")


def test_a_refused_derived_value_blames_the_parameter_that_was_set(tmp_path):
    (tmp_path / "m.net").write_text("species A\nparam kk = 1\nparam k = 2*kk\nA -> @ k\n")
    (tmp_path / "s.toml").write_text(GRAFT.format(model="m.net").replace('"C"', '"A"')
                                     + "[parameters]\nkk = 0.5\n")
    load_scene(tmp_path / "s.toml")
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path / "s.toml", {"kk": "-0.5"})
    assert str(info.value).split(": error: ")[1].startswith(
        "--set kk=-0.5: the model refuses this value: negative rate constant (2*kk = -1) at "
        "m.net:4 (A -> @ k); kk is declared at m.net:2 (param kk = 1)")


@pytest.mark.parametrize("settings, key, message", [
    ({"time.end": "0.3"}, "time.output_every",
     "must lie between time.dt and time.end (time.output_every = 0.5, time.dt = 0.1, time.end = "
     "0.3 from --set): set time.output_every too (e.g. --set time.output_every=0.3)"),
    ({"time.output_every": "0.33"}, "time.output_every",
     "must be a whole multiple of time.dt (time.output_every = 0.33 from --set, time.dt = 0.1): "
     "e.g. --set time.output_every=0.3"),
    ({"time.dt": "0.3"}, "time.end", "must be a whole multiple of time.dt (time.end = 1, "
     "time.dt = 0.3 from --set): set time.end too (e.g. --set time.end=0.9)"),
    ({"time.end": "1.1", "time.dt": "0.3", "time.output_every": "0.3"}, "time.end",
     "must be a whole multiple of time.dt (time.end = 1.1 from --set, time.dt = 0.3 from --set): "
     "e.g. --set time.dt=0.275"),
    ({"time.dt": "3"}, "time.dt", "must be <= time.end (time.dt = 3 from --set, time.end = 1): "
     "e.g. --set time.dt=0.1"),
    ({"time.rtol": "1e-3", "time.scheme": "euler"}, "time.rtol",
     "time.rtol sets an error target, which the fixed steps of time.scheme = 'euler' do not "
     "have: --set time.scheme=trbdf2, or drop --set time.rtol"),
    ({"time.scheme": "trbdf2", "coupling.relaxation": "none"}, "coupling.relaxation",
     "(docs/theory.md §8.6): drop --set coupling.relaxation, or --set time.scheme=euler"),
    ({"mesh.bias_ratio": "3"}, "mesh.bias_ratio", "grades a mesh with mesh.bias = \"center\" "
     "only: set mesh.bias too (--set mesh.bias=center), or drop --set mesh.bias_ratio"),
])
def test_a_rule_across_keys_names_the_values_and_what_to_set(scene_file, settings, key,
                                                             message):
    """The hint names the values, the keys to change and a value that passes the rule."""
    with pytest.raises(SceneError) as info:
        load_scene(scene_file(), settings)
    assert info.value.key == key and "\n" not in str(info.value)
    text = str(info.value).split(": error: ")[1]
    assert text.endswith(message), text
    for _ in range(3):              # following the hints (a fix may meet the next rule) ends
        try:                        # in a valid scene
            load_scene(scene_file(), settings)
            break
        except SceneError as err:
            fixed, value = re.search(r"(?<!drop )--set ([\w.]+)=([^\s,)]+)", str(err)).groups()
            settings = {**settings, fixed: value}
    else:
        pytest.fail(f"the hints did not lead to a valid scene: {settings}")


def test_a_rule_broken_in_the_scene_file_says_what_to_write_there(scene_file):
    euler = GRAFT.replace("output_every = 0.5", 'output_every = 0.5\nscheme = "euler"\n'
                          'rtol = 1e-3')
    with pytest.raises(SceneError, match=r"do not have: `scheme = \"trbdf2\"` in \[time\], or "
                       r"drop time.rtol$"):
        load_scene(scene_file(euler))
    with pytest.raises(SceneError, match=r"time.dt = 0.3\): e.g. `dt = 0.25` in \[time\]$"):
        load_scene(scene_file(GRAFT.replace("dt = 0.1", "dt = 0.3")))
    law = GRAFT.replace('species = "C"', 'species = "C"\nlaw = "(1 - theta)/tau"\ntau = 2')
    with pytest.raises(SceneError, match=r"fixed steps only: drop --set time.scheme and drop "
                       r"time.rtol$"):
        load_scene(scene_file(law.replace("dt = 0.1", "dt = 0.1\nrtol = 1e-3")),
                   {"time.scheme": "trbdf2"})
    with pytest.raises(SceneError, match=r"fixed steps only: drop --set time.rtol$"):
        load_scene(scene_file(law), {"time.scheme": "euler", "time.rtol": "1e-3"})
