"""The house rules that a reader can count: no function over 60 lines and no class over 20
methods in netdsl/ and backends/ (docs/architecture.md)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted([*(ROOT / "netdsl").rglob("*.py"), *(ROOT / "backends").rglob("*.py")])
MAX_FUNCTION_LINES = 60
MAX_METHODS = 20


def _nodes(path: Path):
    return ast.walk(ast.parse(path.read_text(encoding="utf-8")))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_functions_and_classes_stay_small(path):
    too_long, too_wide = [], []
    for node in _nodes(path):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            lines = node.end_lineno - node.lineno + 1
            if lines > MAX_FUNCTION_LINES:
                too_long.append(f"{node.name} (line {node.lineno}): {lines} lines")
        elif isinstance(node, ast.ClassDef):
            methods = sum(isinstance(b, (ast.FunctionDef, ast.AsyncFunctionDef))
                          for b in node.body)
            if methods > MAX_METHODS:
                too_wide.append(f"{node.name} (line {node.lineno}): {methods} methods")
    assert not too_long and not too_wide, too_long + too_wide


def test_the_rule_sees_every_module():
    assert len(SOURCES) > 100 and all(p.suffix == ".py" for p in SOURCES)
