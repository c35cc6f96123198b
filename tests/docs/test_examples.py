"""Every docs/examples/*.py runs to completion (found by glob: a new example is tested too) and
asserts what it shows: its own assert statements check numbers, shapes or files, so a wrong
result fails the run. (The code blocks of README.md and docs/ are run by test_code_blocks.py.)"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "docs" / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))


def test_there_are_examples():
    assert {"well_mixed.py", "equilibrium.py", "scene.py", "own_network.py"} <= \
        {p.name for p in SCRIPTS}


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_example_runs(script, tmp_path):
    """In a subprocess, from an empty working directory, with temporary files kept there."""
    before = sorted(p.name for p in EXAMPLES.iterdir())
    env = {**os.environ, "TMPDIR": str(tmp_path), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout}\n{proc.stderr}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"
    assert sorted(p.name for p in EXAMPLES.iterdir()) == before, "an example wrote into docs/"


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_example_asserts_what_it_shows(script):
    """At least two top-level assert statements, each comparing something."""
    tree = ast.parse(script.read_text())
    asserts = [node for node in tree.body if isinstance(node, ast.Assert)]
    assert len(asserts) >= 2, f"{script.name}: assert the numbers, shapes or files it shows"
    for node in asserts:
        assert any(isinstance(n, (ast.Compare, ast.Call)) for n in ast.walk(node.test)), \
            f"{script.name}:{node.lineno}: an assert that compares nothing"
