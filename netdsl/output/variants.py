"""``variant.json``: the record of one variant of a sweep or a study, in its folder OUT/<name>.

One schema for ``netdsl sweep`` and ``netdsl study``, written and read only here::

    {"settings": {KEY: value text},        the --set overrides that make the variant
     "scene_sha256": hex, "model_sha256": hex,   the scene and model files it ran
     "result": {
       "status": "ok" | "failed", "error": "" or one line (why it failed),
       "wall_s": the task's wall time (s), "cpu_s": its CPU time (s),
       "peak_mb": the worker's peak resident memory during the task (MB),
       "run_s": the run's own time (run.json timings_s.total, s),
       "newton_iterations": mechanics Newton iterations of the run,
       "qoi": {name: value at the final time},
       ... what the command adds: a sweep "profile" (the final profiles it plots), a study
       "warmup_s", "vertices", "tets", "dofs", "h_mm"}}

The record (everything but "result") says what a result depends on; a result is reused
(``--reuse``) only when it finished ``ok`` with exactly that record and the folder still holds
its ``summary.csv``. A failed variant's folder also holds ``FAILED`` with the error line.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from netdsl.output.writers import atomic_write_text

RESULT_FILE = "variant.json"
FAILED_FILE = "FAILED"


def file_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def variant_record(settings: dict[str, str], scene_path: str | Path,
                   model_path: str | Path | None) -> dict:
    """What a variant's result depends on: its settings and the scene and model files (no
    model: a scene of mechanics alone)."""
    return {"settings": dict(settings), "scene_sha256": file_digest(scene_path),
            "model_sha256": None if model_path is None else file_digest(model_path)}


def write_variant(folder: str | Path, record: dict, result: dict) -> None:
    """folder/variant.json (written whole, then renamed into place) and, for a failed result,
    folder/FAILED with its error line (removed for an ok one)."""
    folder = Path(folder)
    if result["status"] != "ok":
        atomic_write_text(folder / FAILED_FILE, result["error"] + "\n")
    else:
        (folder / FAILED_FILE).unlink(missing_ok=True)        # left by an earlier failure
    atomic_write_text(folder / RESULT_FILE, json.dumps({**record, "result": result}, indent=1))


def read_variant(folder: str | Path) -> tuple[dict, dict] | None:
    """(record, result) from folder/variant.json; None when it is missing or unreadable."""
    try:
        saved = json.loads((Path(folder) / RESULT_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(saved, dict) or not isinstance(saved.get("result"), dict):
        return None
    result = saved.pop("result")
    return saved, result


def saved_result(folder: str | Path, record: dict) -> dict | None:
    """The result in folder/variant.json if it finished ok with exactly this record (and the
    run's summary.csv is still there); None otherwise."""
    saved = read_variant(folder)
    if saved is None:
        return None
    old_record, result = saved
    if (old_record != record or result.get("status") != "ok"
            or not (Path(folder) / "summary.csv").is_file()):
        return None
    return result


def earlier_variants(folder: str | Path, tables: tuple[str, ...]) -> tuple[list[Path], bool]:
    """What an earlier sweep or study left in folder: its ``tables`` (sweep.csv, ...), its
    variants' folders (those holding variant.json or FAILED) and the ``.NAME.partial`` /
    ``.NAME.old`` folders of its runs; and whether any variant finished ok (only then is the
    folder worth keeping: see `netdsl.output.writers.claim_folder`)."""
    folder = Path(folder)
    if not folder.is_dir():
        return [], False
    found = [folder / t for t in tables if (folder / t).exists()]
    ok = False
    for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
        if (sub / RESULT_FILE).exists() or (sub / FAILED_FILE).exists():
            found.append(sub)
            saved = read_variant(sub)
            ok = ok or (saved is not None and saved[1].get("status") == "ok")
        elif sub.name.startswith(".") and sub.name.endswith((".partial", ".old")):
            found.append(sub)
    return found, ok
