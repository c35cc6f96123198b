"""Every fenced code block of README.md and docs/**/*.md is executed, checked or skipped for a
reason that the page shows.

The rules, by the block's language tag and the HTML comment on the line before it:

- ``<!-- not-run: REASON -->`` before a block: not run; the reason must be given (a few words).
- ``<!-- file: NAME -->`` before a block: its text is written to NAME in the page's working
  folder, for the blocks after it (a ``.net`` model, a scene, a gmsh ``.geo``).
- ``python``: run as a script; ``bash``/``sh``: run by ``bash -e``; ``console``: the ``$ ``
  lines are run and every other non-empty line must appear in their output. The paper's scenes
  run coarse: a ``netdsl simulate|sweep|sensitivity`` command on a ``models/*.toml`` scene
  without ``--resolution`` gets ``--resolution coarse``.
- ``toml`` without a file marker: must parse; ``net``: must load as a model.
- ``text`` and other tags (syntax summaries, sample output): need a not-run reason.
- no tag: only README.md's first block, the set-up commands, which ``.ci/run`` executes (its
  second line); checked here to be two command lines and what ``.ci/run`` reads.

The blocks of one page run in order in one temporary folder that holds a copy of ``models/``
and ``docs/examples/``, with the venv's ``bin`` first on PATH.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^(?P<indent>\s*)```(?P<lang>[\w+-]*)\s*$")
MARKER = re.compile(r"^\s*<!--\s*(?P<kind>not-run|file):\s*(?P<value>.*?)\s*-->\s*$")
SCENE_COMMAND = re.compile(r"(netdsl\s+(?:simulate|sweep|sensitivity)\s+models/\S+\.toml)")
TIMEOUT_S = 300


@dataclass
class Block:
    page: Path
    line: int          # 1-based line of the opening fence
    lang: str
    text: str
    marker: tuple[str, str] | None

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks_of(page: Path) -> list[Block]:
    """The fenced blocks of a page, with the marker comment on the line before each."""
    lines = page.read_text(encoding="utf-8").splitlines()
    found, i = [], 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        indent, start = match["indent"], i
        i += 1
        body = []
        while i < len(lines) and lines[i].strip() != "```":
            body.append(lines[i][len(indent):] if lines[i].startswith(indent) else lines[i])
            i += 1
        assert i < len(lines), f"{page.relative_to(ROOT)}:{start + 1}: unclosed code block"
        found.append(Block(page, start + 1, match["lang"], "\n".join(body) + "\n",
                           _marker(lines, start)))
        i += 1
    return found


def _marker(lines: list[str], fence: int) -> tuple[str, str] | None:
    k = fence - 1
    while k >= 0 and not lines[k].strip():
        k -= 1
    match = MARKER.match(lines[k]) if k >= 0 else None
    return (match["kind"], match["value"]) if match else None


ALL_BLOCKS = [block for page in PAGES for block in blocks_of(page)]


def rule_of(block: Block) -> str:
    """Which rule applies: 'setup', 'skip', 'file', 'python', 'shell', 'console', 'toml', 'net';
    AssertionError when none does."""
    if block.marker and block.marker[0] == "not-run":
        assert len(block.marker[1].split()) >= 2, \
            f"{block.where}: a not-run block needs a reason of a few words"
        return "skip"
    if block.marker and block.marker[0] == "file":
        assert block.marker[1], f"{block.where}: <!-- file: NAME --> needs a name"
        return "file"
    if block.lang == "" and block.page == ROOT / "README.md" and block.line == \
            blocks_of(block.page)[0].line:
        return "setup"
    rules = {"python": "python", "bash": "shell", "sh": "shell", "console": "console",
             "toml": "toml", "net": "net"}
    assert block.lang in rules, (
        f"{block.where}: a ```{block.lang or '(no tag)'} block needs <!-- not-run: REASON --> "
        "or <!-- file: NAME --> on the line before it")
    return rules[block.lang]


def test_pages_are_found():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    assert {"README.md", "docs/architecture.md", "docs/theory.md"} <= names
    assert any(name.startswith("docs/guide/") for name in names)


@pytest.mark.parametrize("block", ALL_BLOCKS, ids=[b.where for b in ALL_BLOCKS])
def test_every_block_has_a_rule(block):
    rule_of(block)


def test_readme_setup_block_is_what_ci_runs():
    """The first block holds exactly the two set-up command lines; .ci/run runs the second."""
    first = blocks_of(ROOT / "README.md")[0]
    assert rule_of(first) == "setup"
    commands = first.text.strip().splitlines()
    assert len(commands) == 2 and all(c.startswith("bash scripts/setup.sh") for c in commands)
    awk = subprocess.run(["awk", "/^```/{n++; next} n==1{print}", str(ROOT / "README.md")],
                         capture_output=True, text=True, check=True).stdout.splitlines()
    assert awk[1] == commands[1]
    assert "pytest" in commands[1]


def _workdir(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "models", tmp_path / "models")
    shutil.copytree(ROOT / "docs" / "examples", tmp_path / "docs" / "examples")
    return tmp_path


def _env(work: Path) -> dict[str, str]:
    path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"
    return {**os.environ, "PATH": path, "MPLBACKEND": "Agg", "TMPDIR": str(work),
            "PYTHONUNBUFFERED": "1"}


def coarse(command: str) -> str:
    """The paper's scenes (models/*.toml, reference meshes) run coarse: add --resolution coarse
    to a scene command without one."""
    if "--resolution" in command:
        return command
    return SCENE_COMMAND.sub(r"\1 --resolution coarse", command)


def _run(argv: list[str], block: Block, work: Path) -> str:
    proc = subprocess.run(argv, cwd=work, env=_env(work), capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    assert proc.returncode == 0, (f"{block.where} failed (exit {proc.returncode}):\n"
                                  f"{block.text}\n--- stdout\n{proc.stdout[-3000:]}\n"
                                  f"--- stderr\n{proc.stderr[-3000:]}")
    return proc.stdout + proc.stderr


def execute(block: Block, work: Path) -> None:
    rule = rule_of(block)
    if rule == "file":
        target = work / block.marker[1]
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(block.text, encoding="utf-8")
    elif rule == "python":
        script = work / f"_block_{block.line}.py"
        script.write_text(block.text, encoding="utf-8")
        _run([sys.executable, str(script)], block, work)
    elif rule == "shell":
        _run(["bash", "-e", "-o", "pipefail", "-c", coarse(block.text)], block, work)
    elif rule == "console":
        commands = [ln[2:] for ln in block.text.splitlines() if ln.startswith("$ ")]
        expected = [ln.strip() for ln in block.text.splitlines()
                    if ln.strip() and not ln.startswith("$ ")]
        output = _run(["bash", "-e", "-c", coarse("\n".join(commands))], block, work)
        for line in expected:
            assert line in output, f"{block.where}: {line!r} not in the output:\n{output}"
    elif rule == "toml":
        tomllib.loads(block.text)
    elif rule == "net":
        import netdsl
        netdsl.load_model(block.text)


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_page_blocks_run(page, tmp_path):
    """The page's blocks in order, in one working folder."""
    work = _workdir(tmp_path)
    for block in blocks_of(page):
        execute(block, work)
