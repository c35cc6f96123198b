"""The scene keys of the mixed formulation: material.formulation and material.volumetric reach
the mechanics settings, and the rules of the formulation are errors that name a key."""

import textwrap
from pathlib import Path

import pytest

from netdsl.errors import SceneError
from netdsl.scene.plan import make_plan
from netdsl.scene.schema import load_scene

MODEL = Path(__file__).parents[2] / "models" / "aneurysm.net"
SCENE = """
model = "{model}"
[mesh]
builtin = "tube"
divisions = [1, 2, 2]
element_order = {order}
[material]
{material}
[growth]
tensor = "area"
species = "MMP"
[boundary.rollers]
x0 = "x"
y0 = "y"
z0 = "z"
[time]
end = 0.1
dt = 0.1
"""
MIXED = """
formulation = "mixed"
energy = "c1*(I1bar - 3)"
volumetric = "K/2*log(J)^2"
c1 = 0.5
K = 500.0
"""


def plan(tmp_path, material, order=2, settings=None):
    path = tmp_path / "s.toml"
    path.write_text(SCENE.format(model=MODEL, material=textwrap.dedent(material), order=order))
    return make_plan(load_scene(path, settings))


def test_a_mixed_material_reaches_the_solver_arguments(tmp_path):
    p = plan(tmp_path, MIXED)
    m = p.mechanics
    args = m.solver_arguments()
    assert args["formulation"] == "mixed" and args["law"].volumetric == "K/2*log(J)^2"
    assert args["law"].params == ("K", "c1") and args["law"].values == (500.0, 0.5)
    assert "(mixed: the volumetric part at each element's mean dilatation)" in p.describe()
    default = plan(tmp_path, "c1 = 1.6667\n").mechanics
    assert default.solver_arguments()["formulation"] == "displacement"


@pytest.mark.parametrize("material, order, settings, key, words", [
    (MIXED, 1, None, "material.formulation",
     "needs P2 elements (mesh.element_order = 2; J is constant in a linear tetrahedron, so "
     "P1 still locks): e.g. `element_order = 2` in [mesh], or `formulation = "
     "\"displacement\"` in [material]"),
    (MIXED, 2, {"mesh.element_order": "1"}, "material.formulation",
     "e.g. --set mesh.element_order=2, or set material.formulation too (--set "
     "material.formulation=displacement)"),
    ('formulation = "mixed"\nc1 = 1.0\n', 2, None, "material.volumetric",
     "the mixed formulation needs a volumetric part U(J): write the law as text, e.g. energy "
     "= \"c1*(I1bar - 3)\" and volumetric = \"K/2*log(J)^2\" in [material] (not model)"),
    ('formulation = "mixed"\nenergy = "c1*(I1bar - 3)"\nc1 = 1.0\n', 2, None,
     "material.volumetric", "e.g. volumetric = \"K/2*log(J)^2\" in [material] (with K)"),
    (MIXED.replace("c1*(I1bar - 3)", "c1*(I1 - 3) - 2*c1*log(J)"), 2, None, "material.energy",
     "the energy of a mixed law must not read J"),
    ('formulation = "mixd"\n', 2, None, "material.formulation", "mixed"),
    ('volumetric = "K/2*log(J)^2"\n', 2, None, "material.volumetric",
     "has its own volumetric part"),
    ('energy = "c1*(I1bar - 3)"\nvolumetric = "K/2*log(I1)^2"\nc1 = 1.0\nK = 1.0\n', 2, None,
     "material.volumetric", "undefined name(s) 'I1' (invariants: J;"),
])
def test_scene_errors_of_the_mixed_formulation_name_the_key(tmp_path, material, order,
                                                            settings, key, words):
    with pytest.raises(SceneError) as err:
        plan(tmp_path, material, order, settings)
    assert err.value.key == key and words in str(err.value), str(err.value)
