"""``checkpoint.npz``: a run's state after an output step, to resume from (``--resume``)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from netdsl.driver.stepper import GrowthStepper
from netdsl.errors import NetdslError
from netdsl.output.writers import atomic_write
from netdsl.scene.plan import Plan


class Checkpoint:
    """``checkpoint.npz``: the stepper's state after an output step, and the plan's fingerprint
    (scene with defaults + model hash) that a resumed run must match."""

    def __init__(self, path: Path, plan: Plan):
        self.path, self.fingerprint = path, plan.fingerprint

    def save(self, stepper: GrowthStepper, step: int, write: bool) -> None:
        arrays = stepper.arrays()       # on every rank: the state is collective under MPI
        if not write:
            return
        meta = json.dumps({"step": step, "newton_total": stepper.newton_total,
                           "fingerprint": self.fingerprint})
        buffer = io.BytesIO()
        np.savez(buffer, meta=np.array(meta), **arrays)
        atomic_write(self.path, lambda f: f.write(buffer.getvalue()), mode="wb")

    def check(self) -> dict:
        """The checkpoint's metadata, after checking that it exists, is readable and matches
        the plan (a NetdslError otherwise); touches nothing on disk."""
        if not self.path.is_file():
            raise NetdslError(f"--resume: no checkpoint at {self.path} (nothing to resume: "
                              "run without --resume to start the run)")
        try:
            with np.load(self.path) as data:
                meta = json.loads(str(data["meta"]))
        except (OSError, KeyError, ValueError, EOFError):
            raise NetdslError(f"--resume: no readable checkpoint at {self.path}") from None
        changed = _differences(meta.get("fingerprint", {}), self.fingerprint)
        if changed:
            raise NetdslError(f"--resume: the checkpoint in {self.path.parent} was written with "
                              f"other settings ({', '.join(changed[:8])}); resume with the same "
                              "scene, model and --set")
        return meta

    def load(self, stepper: GrowthStepper) -> int:
        """Restore the stepper; returns the step index saved."""
        meta = self.check()
        with np.load(self.path) as data:
            stepper.restore({k: data[k] for k in data.files if k != "meta"},
                            meta["newton_total"], int(meta["step"]))
        return int(meta["step"])


def _differences(a, b, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two nested dicts."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b))
                for d in _differences(a.get(k), b.get(k), f"{prefix}{k}.")]
    return [] if a == b else [prefix.rstrip(".")]
