"""Write a benchmark's measured figures to docs/reports/<name>.md, with the machine and the date.

Each benchmark script that measures something a user reads calls :func:`write_report` when run
with ``--report`` (the file is replaced; the command line that wrote it is in its header).
"""

from __future__ import annotations

import contextlib
import io
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "docs" / "reports"


def machine() -> str:
    """One line: OS, CPU model, cores, memory (GiB), Python, and the load average now."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
        memory = f"{mem:.0f} GiB"
    except (ValueError, OSError):
        memory = "memory unknown"
    load = "{:.1f} {:.1f} {:.1f}".format(*os.getloadavg())
    return (f"{platform.system()} {platform.release()}, {cpu}, {os.cpu_count()} cores, "
            f"{memory}, Python {platform.python_version()}; load average {load} at the end")


def write_report(name: str, title: str, body: str, *, argv: list[str] | None = None,
                 folder: Path = REPORTS) -> Path:
    """Write ``folder/name.md``: a title, who wrote it (script and command line), when and on
    what machine, then ``body`` (Markdown). Returns the path."""
    argv = sys.argv if argv is None else argv
    script = Path(argv[0]).resolve()
    try:
        script_name = script.relative_to(ROOT).as_posix()
    except ValueError:
        script_name = script.name
    command = " ".join(["python", script_name, *argv[1:]])
    header = (f"# {title}\n\n"
              f"Written by `{script_name}` on {time.strftime('%Y-%m-%d %H:%M %Z')}.\n\n"
              f"- command: `{command}`\n- machine: {machine()}\n\n")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.md"
    tmp = path.with_suffix(".md.partial")
    tmp.write_text(header + body.rstrip() + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def pop_report_option(default: Path) -> Path | None:
    """Remove ``--report [FILE.md]`` from sys.argv (for scripts whose own parser does not know
    it); the report's path (``default`` without a file name), or None without the option."""
    if "--report" not in sys.argv:
        return None
    k = sys.argv.index("--report")
    sys.argv.pop(k)
    if k < len(sys.argv) and sys.argv[k].endswith(".md"):
        return Path(sys.argv.pop(k))
    return default


class _Tee(io.StringIO):
    def write(self, text: str) -> int:
        sys.__stdout__.write(text)
        return super().write(text)

    def flush(self) -> None:
        sys.__stdout__.flush()


@contextlib.contextmanager
def printed():
    """Print as usual and keep a copy of standard output (``.getvalue()``)."""
    tee = _Tee()
    with contextlib.redirect_stdout(tee):
        yield tee


def text_block(text: str) -> str:
    """A script's plain-text table as a Markdown block that the docs tests do not run."""
    return ("<!-- not-run: the benchmark's output as printed -->\n```text\n"
            + text.rstrip() + "\n```\n")


def run_and_report(main, name: str, title: str, intro: str = "") -> None:
    """Run ``main()``; with ``--report [FILE.md]`` on the command line, also write what it
    printed to FILE.md (default docs/reports/<name>.md)."""
    argv = list(sys.argv)
    path = pop_report_option(REPORTS / f"{name}.md")
    with printed() as out:
        main()
    if path is not None:
        body = intro + out.getvalue() if out.getvalue().lstrip().startswith("|") else \
            intro + text_block(out.getvalue())
        write_report(path.stem, title, body, argv=argv, folder=path.resolve().parent)
        print(f"wrote {path}", file=sys.stderr)
