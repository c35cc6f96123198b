"""The backend registry and contract: a third-party backend registered through the
`netdsl.backends` entry-point group runs a scene, and the driver uses only the contract."""

import csv
import textwrap

import numpy as np
import pytest

from netdsl.backend import (VERTEX_FIELDS, BackendUnavailable, DiffusionSolver, MechanicsSolver,
                            available_backends, get_backend)
from netdsl.cli import main

TOY = '''
"""A third-party backend: its own class, the contract's members only, operators borrowed from
the scikit-fem backend behind proxies that record every member the driver touches."""

from netdsl.backend import FiniteElementBackend
from netdsl.backends.skfem import Diffusion, GrowthMechanics

USED = set()
CONTRACT = {"mechanics": {"solve", "state", "restore", "vertex_fields", "volume", "extremes"},
            "diffusion": {"step", "total"}}


class _Proxy:
    def __init__(self, kind, inner):
        self._kind, self._inner = kind, inner

    def __getattr__(self, name):
        if name not in CONTRACT[self._kind]:
            raise AttributeError(f"the driver used {self._kind}.{name}, not in the contract")
        USED.add(f"{self._kind}.{name}")
        return getattr(self._inner, name)


class ToyBackend(FiniteElementBackend):
    name = "toy"

    def mechanics(self, mesh, settings):
        return _Proxy("mechanics", GrowthMechanics(mesh.points, mesh.tets, mesh.boundaries,
                                                   **settings.solver_arguments()))

    def diffusion(self, mesh, D, linear):
        return _Proxy("diffusion", Diffusion(mesh.points, mesh.tets, D, linear=linear))


class BrokenBackend(FiniteElementBackend):
    name = "broken"

    def check(self):
        from netdsl.backend import BackendUnavailable
        raise BackendUnavailable("backend 'broken' needs libfoo: apt-get install libfoo")
'''


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """Install the toy package and its entry points on sys.path (as pip would)."""
    site = tmp_path / "site"
    (site / "toy_netdsl").mkdir(parents=True)
    (site / "toy_netdsl" / "__init__.py").write_text(TOY)
    info = site / "toy_netdsl-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-netdsl\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [netdsl.backends]
        toy = toy_netdsl:ToyBackend
        broken = toy_netdsl:BrokenBackend
        """))
    monkeypatch.syspath_prepend(str(site))
    import toy_netdsl
    toy_netdsl.USED.clear()
    yield toy_netdsl


def summary(folder):
    with open(folder / "summary.csv") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def test_a_registered_third_party_backend_runs_a_scene_through_the_contract(toy, tmp_path):
    assert {"toy", "broken", "skfem", "ode"} <= set(available_backends())
    common = ["--resolution", "coarse", "--set", "time.end=1.0", "--set", "time.dt=0.1",
              "--set", "Dc=1e-4"]                           # a diffusing species: both operators
    assert main(["simulate", "models/graft_case1.toml", "--backend", "toy",
                 "--out", str(tmp_path / "toy"), *common]) == 0
    assert main(["simulate", "models/graft_case1.toml", "--out", str(tmp_path / "skfem"),
                 *common]) == 0
    assert summary(tmp_path / "toy") == summary(tmp_path / "skfem")
    # (mechanics.restore is used only by --resume, tests/test_resume.py)
    assert toy.USED == {"mechanics.solve", "mechanics.vertex_fields", "mechanics.volume",
                        "mechanics.state", "mechanics.extremes", "diffusion.step"}


def test_the_built_in_operators_satisfy_the_protocols():
    from netdsl.backends.skfem import Diffusion, GrowthMechanics
    from netdsl.meshes import builtin_mesh
    from netdsl.scene.plan import make_plan
    from netdsl.scene.schema import load_scene

    plan = make_plan(load_scene("models/graft_case1.toml", {"mesh.resolution": '"coarse"'}))
    backend = get_backend("skfem")
    mech = backend.mechanics(plan.mesh, plan.mechanics)
    assert isinstance(mech, MechanicsSolver) and isinstance(mech, GrowthMechanics)
    info = mech.solve(np.ones(plan.mesh.num_vertices))
    assert info.iterations == 0 and info.time_assembly >= 0
    fields = mech.vertex_fields()
    assert set(fields) == set(VERTEX_FIELDS)
    nv = plan.mesh.num_vertices
    for name, (shape, _, _) in VERTEX_FIELDS.items():
        assert fields[name].shape == ((nv, 3) if shape == "[nv, 3]" else
                                      (nv, 6) if shape == "[nv, 6]" else (nv,)), name
    mesh = builtin_mesh("graft", "coarse")
    diffusion = backend.diffusion(mesh, np.array([1e-3]))
    assert isinstance(diffusion, DiffusionSolver) and isinstance(diffusion, Diffusion)
    assert backend.reactions(mesh, plan.system) is None and backend.is_root


def test_backends_that_cannot_run_say_so_in_one_line(toy, tmp_path, capsys):
    with pytest.raises(BackendUnavailable, match="unknown backend 'nope'; registered: "):
        get_backend("nope")
    cases = {"ode": "[backend]: error: backend 'ode' cannot run a finite-element scene (it is "
                    "for well-mixed networks: netdsl simulate MODEL.net)",
             "nope": "[backend]: error: unknown backend 'nope'; registered: broken, dolfinx, "
                     "ode, skfem, toy",
             "broken": "backend 'broken' needs libfoo: apt-get install libfoo"}
    for name, message in cases.items():
        assert main(["simulate", "models/graft_case1.toml", "--backend", name,
                     "--resolution", "coarse", "--out", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    scene = tmp_path / "s.toml"
    scene.write_text(open("models/graft_case1.toml").read()
                     .replace('model = "graft.net"', 'model = "%s"' % (
                         __import__("pathlib").Path("models/graft.net").resolve()))
                     .replace('backend = "skfem"', 'backend = "ode"'))
    assert main(["simulate", str(scene), "--out", str(tmp_path / "o")]) == 2
    assert "[backend]: error: backend 'ode' cannot run" in capsys.readouterr().err
