"""The module cache: same system -> no re-derivation, and numba machine code reused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from netdsl.codegen import cache, compile_system, derive
from netdsl.network.functions import hill_value

PROBE = """
import importlib.util, json, sys, time
t0 = time.perf_counter()
spec = importlib.util.spec_from_file_location("netdsl_test_systems", {conftest!r})
systems = importlib.util.module_from_spec(spec)
spec.loader.exec_module(systems)
import numpy as np
from netdsl.codegen import compile_system, derive
from netdsl.chemistry.stepper import step_points
from netdsl.chemistry.wellmixed import simulate_well_mixed
cs = compile_system(systems.aneurysm(), {cache!r})
cs.warmup()
step_points(cs, np.zeros((2, 4)), np.full((2, 1), 0.5), None, 0.05)
simulate_well_mixed(cs, np.zeros(4), [0.5], None, 1.0, 0.5)
from netdsl.chemistry.drivers import drivers
d = drivers(cs)
kernels = [cs.kernels.rates, cs.kernels.jacobian, d.be_step, d.extrapolate]
print(json.dumps({{"derivations": derive.DERIVATIONS, "seconds": time.perf_counter() - t0,
                  "hits": [sum(k.stats.cache_hits.values()) for k in kernels],
                  "misses": [sum(k.stats.cache_misses.values()) for k in kernels]}}))
"""


def run_probe(directory: Path) -> dict:
    code = PROBE.format(conftest=str(Path(__file__).parents[1] / "conftest.py"),
                        cache=str(directory))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_second_compile_in_process_does_not_rederive(systems, tmp_path):
    aneurysm = systems["aneurysm"]
    before = derive.DERIVATIONS
    first = compile_system(aneurysm(n=1.3), tmp_path)
    second = compile_system(aneurysm(n=1.3), tmp_path)
    assert derive.DERIVATIONS == before + 1
    assert second.path == first.path and second.key == first.key


def test_key_depends_on_structure_not_on_values(systems):
    aneurysm, graft = systems["aneurysm"], systems["graft"]
    a = cache.system_key(aneurysm(), "1")
    assert a == cache.system_key(aneurysm(n=1.3, ec50=0.7), "1")
    assert a != cache.system_key(graft(), "1")
    assert a != cache.system_key(aneurysm(), "2")


def test_a_new_parameter_value_reuses_the_module(systems, tmp_path):
    aneurysm = systems["aneurysm"]
    before = derive.DERIVATIONS
    first = compile_system(aneurysm(n=1.3), tmp_path)
    second = compile_system(aneurysm(n=1.7, ec50=0.6), tmp_path)
    assert derive.DERIVATIONS == before + 1
    assert second.kernels is first.kernels and len(list(tmp_path.glob("*.py"))) == 1
    assert "1.3" not in first.source and "1.7" not in first.source
    assert second.p_default.tolist() == [1.7, 0.6, 1.0, 1.0]
    assert first.p_default.tolist() == [1.3, 0.5, 1.0, 1.0]
    c, f = np.full((1, 4), 0.2), np.full((1, 1), 0.5)
    assert second.rates(c, f)[0, 0] == pytest.approx(hill_value(0.5, 1.7, 0.6) - 0.2, rel=1e-12)
    assert first.rates(c, f)[0, 0] == pytest.approx(hill_value(0.5, 1.3, 0.5) - 0.2, rel=1e-12)


@pytest.mark.slow
def test_new_process_neither_rederives_nor_recompiles(tmp_path):
    cold = run_probe(tmp_path)
    warm = run_probe(tmp_path)
    assert cold["derivations"] == 1 and all(m > 0 for m in cold["misses"])
    assert warm["derivations"] == 0
    assert all(h > 0 for h in warm["hits"]) and not any(warm["misses"])
    assert warm["seconds"] < cold["seconds"]


def test_default_directory_follows_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("NETDSL_CACHE", str(tmp_path))
    assert cache.cache_dir() == tmp_path
    monkeypatch.delenv("NETDSL_CACHE")
    assert cache.cache_dir() == Path.home() / ".cache" / "netdsl"
    assert np.all(cache.cache_dir(tmp_path) == tmp_path)


ONE_CACHE = """
import importlib.util, json
spec = importlib.util.spec_from_file_location("netdsl_test_systems", {conftest!r})
systems = importlib.util.module_from_spec(spec)
spec.loader.exec_module(systems)
from netdsl.backends.skfem.assembly import kernels
from netdsl.chemistry.drivers import drivers
from netdsl.codegen import compile_system, derive
from netdsl.mechanics.material import law_module
cs = compile_system(systems.aneurysm())
modules = [cs.kernels, drivers(cs), law_module(), kernels()]
print(json.dumps({{"derivations": derive.DERIVATIONS, "files": [m.__file__ for m in modules]}}))
"""


def test_network_and_material_kernels_share_the_one_cache_and_are_reused(tmp_path):
    code = ONE_CACHE.format(conftest=str(Path(__file__).parents[1] / "conftest.py"))
    env = {**os.environ, "NETDSL_CACHE": str(tmp_path)}

    def run():
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env=env)
        return json.loads(out.stdout.strip().splitlines()[-1])

    cold = run()
    files = [Path(f) for f in cold["files"]]
    assert all(f.parent == tmp_path for f in files)
    assert [f.name.split("_")[1] for f in files] == ["kernels", "ode", "law", "skfem"]
    written = {f: f.stat().st_mtime_ns for f in tmp_path.glob("*.py")}
    assert set(written) == set(files)
    warm = run()
    assert warm["files"] == cold["files"] and warm["derivations"] == 0
    assert {f: f.stat().st_mtime_ns for f in tmp_path.glob("*.py")} == written


def test_load_module_writes_once_and_keys_by_content_and_dependencies(tmp_path):
    source = "VALUE = 3\n"
    first = cache.load_module(source, "netdsl_test", directory=tmp_path)
    path = Path(first.__file__)
    assert first.VALUE == 3 and path.parent == tmp_path
    assert path.name == f"netdsl_test_{cache.text_key(source)[:cache.KEY_DIGITS]}.py"
    stamp = path.stat().st_mtime_ns

    def must_not_generate():
        raise AssertionError("the source of a cached module was generated again")

    key = cache.text_key(source)
    assert cache.load_module(must_not_generate, "netdsl_test", key=key,
                             directory=tmp_path) is first
    assert path.stat().st_mtime_ns == stamp
    dependency = tmp_path / "dependency.py"
    dependency.write_text("A = 1\n")
    other = cache.load_module(source, "netdsl_test", depends=[dependency], directory=tmp_path)
    assert other is not first and other.VALUE == 3
    dependency.write_text("A = 2\n")
    assert cache.load_module(source, "netdsl_test", depends=[dependency],
                             directory=tmp_path) not in (first, other)


def test_a_new_parameter_value_in_a_new_process_compiles_nothing(tmp_path):
    """The issue's reproducer: netdsl simulate MODEL.net --set kd=... with a value not seen."""
    model = Path(__file__).parents[2] / "models" / "aneurysm.net"
    env = {**os.environ, "NETDSL_CACHE": str(tmp_path / "cache")}

    def simulate(kd: str) -> tuple[str, np.ndarray]:
        out = tmp_path / f"kd{kd}.csv"
        run = subprocess.run([sys.executable, "-m", "netdsl", "simulate", str(model),
                              "--t-end", "2", "--dt", "0.5", "--set", "TGFb=0.5",
                              "--set", f"kd={kd}", "--out", str(out)],
                             capture_output=True, text=True, check=True, env=env)
        return run.stderr, np.loadtxt(out, delimiter=",", skiprows=1)

    cold, first = simulate("1.3")
    assert "netdsl: compiling kernels for 4 species of network 'aneurysm'" in cold
    warm, second = simulate("1.4")
    assert "compiling" not in warm
    assert len(list((tmp_path / "cache").glob("netdsl_kernels_*.py"))) == 1
    # MAPK' = Hill(0.5) - kd MAPK from 0: MAPK(t) = 0.5 (1 - exp(-kd t)) / kd
    for kd, table in ((1.3, first), (1.4, second)):
        assert table[:, 1] == pytest.approx(0.5 * (1 - np.exp(-kd * table[:, 0])) / kd,
                                            rel=1e-6, abs=1e-9)
