"""The run manager: drives a `GrowthStepper` through a plan's times and owns the run folder.

It writes the time series (``fields.xdmf`` + ``fields.h5``), ``summary.csv`` and the geometry's
measures (`netdsl.output.tube` for the built-in tube) at every output time, a checkpoint after
each (``checkpoint.npz``; ``resume=True`` continues from it), ``run.json`` at the end, and shows
progress. Under MPI every rank steps; only the backend's root rank writes files.
"""

from __future__ import annotations

import io
import json
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from netdsl.backend import get_backend
from netdsl.driver.stepper import GrowthStepper
from netdsl.driver.timing import Progress, Timer
from netdsl.errors import Interrupted, NetdslError
from netdsl.output.tube import measures_for
from netdsl.output.writers import (SummaryWriter, TimeSeriesWriter, atomic_write,
                                   atomic_write_text, prepare_folder, summary_columns,
                                   summary_row)
from netdsl.scene.plan import Plan


class Checkpoint:
    """``checkpoint.npz``: the stepper's state after an output step, and the plan's fingerprint
    (scene with defaults + model hash) that a resumed run must match."""

    def __init__(self, path: Path, plan: Plan):
        self.path, self.fingerprint = path, plan.fingerprint

    def save(self, stepper: GrowthStepper, step: int, write: bool) -> None:
        arrays = stepper.state()        # on every rank: the state is collective under MPI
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


class _Signals:
    """SIGTERM and SIGINT (Ctrl-C) as Interrupted, deferred to the end of an output write so
    that the time series, the summary and the checkpoint always hold the same output times."""

    def __init__(self):
        self.depth, self.pending = 0, None

    def handler(self, signum, frame):
        if self.depth:
            self.pending = signum
            return
        raise Interrupted(f"interrupted by {signal.Signals(signum).name}", signum=signum)

    @contextmanager
    def hold(self):
        """Signals are held and then dropped: for the last files of a run that is complete."""
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
            self.pending = None

    @contextmanager
    def critical(self):
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
        if self.pending is not None and not self.depth:
            signum, self.pending = self.pending, None
            raise Interrupted(f"interrupted by {signal.Signals(signum).name}", signum=signum)


@contextmanager
def _stop_on_sigterm():
    """Turn SIGTERM and SIGINT into Interrupted so that writers close cleanly; yields the
    `_Signals` whose ``critical()`` defers them."""
    signals = _Signals()
    previous = {}
    try:
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, signals.handler)
    except ValueError:            # not the main thread: leave signals alone
        for sig, old in previous.items():
            signal.signal(sig, old)
        yield signals
        return
    try:
        yield signals
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


RESULT_FILES = ("fields.xdmf", "fields.h5", "summary.csv", "run.json", "checkpoint.npz",
                "thickness_vs_z.csv")
"""What a run writes into its folder (plus ``*.png`` plots); --overwrite removes these."""


def _previous_results(out: Path) -> list[Path]:
    if not out.is_dir():
        return []
    return sorted([p for p in (out / name for name in RESULT_FILES) if p.exists()]
                  + list(out.glob("*.png")))


def _clear_results(out: Path, found: list[Path]) -> None:
    for path in found:
        try:
            path.unlink()
        except OSError as err:
            raise NetdslError(f"{path}: error: cannot remove the earlier result: "
                              f"{err.strerror}") from None


class _NullWriter:
    """Stands in for the output writers on MPI ranks other than the root."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def write(self, *args) -> None:
        return None


def run(plan: Plan, out_dir: str | Path, *, progress: bool = True, plot: bool = False,
        resume: bool = False, settings: dict | None = None, describe: bool = False,
        overwrite: bool = True) -> dict:
    """Run a plan into out_dir; returns the report also written to ``run.json``.

    ``settings`` (the ``--set`` overrides as given) are recorded in the report only: what a
    run computes is fixed by the plan. A folder holding an earlier run's results
    (`RESULT_FILES`, PNGs) is refused with ``overwrite=False`` (the CLI's default) and
    cleared first otherwise; ``resume=True`` first checks the checkpoint, before creating
    anything. ``run.json`` gets ``status``: "completed", "interrupted" (a signal; with the
    resume hint) or "failed" (with the error).
    """
    backend = get_backend(plan.backend)
    root = backend.is_root
    out = Path(out_dir)
    checkpoint = Checkpoint(out / "checkpoint.npz", plan)
    if resume:
        checkpoint.check()
    elif root:
        found = _previous_results(out)
        if found and not overwrite:
            raise NetdslError(f"{out}: error: the folder holds the results of an earlier run "
                              f"({', '.join(p.name for p in found[:4])}"
                              f"{', ...' if len(found) > 4 else ''})\n  hint: pass --overwrite "
                              "to replace them, --resume to continue that run, or choose "
                              "another --out")
        if found:
            _clear_results(out, found)
    if root:
        prepare_folder(out)
    if describe and root:
        print(plan.describe(), file=sys.stderr)
    started = time.perf_counter()
    timer = Timer()
    stepper = GrowthStepper(plan, backend, timer)
    show = Progress(plan.times[-1], progress and root)
    hooks = measures_for(plan.mesh) if plan.mechanics is not None else []
    species_out = stepper.names + plan.prescribed
    columns = summary_columns(species_out, [c for h in hooks for c in h.columns])
    weights = plan.mesh.lumped_vertex_volumes()
    first, resume_until = 1, None
    if resume:
        done = checkpoint.load(stepper)
        first, resume_until = done + 1, float(plan.times[done])
        print(f"resuming after t = {resume_until:g} year", file=sys.stderr)
    if root:
        series = TimeSeriesWriter(out, plan.mesh, resume_until=resume_until)
        summary = SummaryWriter(out / "summary.csv", columns, resume_until=resume_until)
    else:
        series = summary = _NullWriter()

    def partial_report(status: str, err: Exception) -> None:
        if not root:
            return
        timings = dict(timer.seconds)
        timings["total"] = time.perf_counter() - started
        written = [float(t) for t in getattr(series, "times", [])]
        try:
            written = [float(plan.times[int(checkpoint.check()["step"])])]
        except NetdslError:
            pass                   # no checkpoint yet: the series' times
        report = {"status": status, "message": str(err).splitlines()[0] if str(err) else "",
                  "last_output_time": written[-1] if written else None,
                  "timings_s": timings, "newton_iterations": stepper.newton_total,
                  "backend": plan.backend, "settings": dict(settings or {})}
        if status == "interrupted" and checkpoint.path.exists():
            report["resume"] = (f"netdsl simulate {plan.scene.path} --out {out} --resume "
                                "(with the same --set options)")
        try:
            atomic_write_text(out / "run.json", json.dumps(report, indent=2) + "\n")
        except NetdslError:
            pass

    try:
        _loop(plan, stepper, series, summary, checkpoint, timer, show, hooks, species_out,
              weights, root, resume, first)
    except Interrupted as err:
        partial_report("interrupted", err)
        raise
    except NetdslError as err:
        partial_report("failed", err)
        raise
    timings = dict(timer.seconds)
    timings["total"] = time.perf_counter() - started
    report = {"status": "completed", "timings_s": timings,
              "newton_iterations": stepper.newton_total, "time_steps": stepper.time_steps(),
              "vertices": plan.mesh.num_vertices, "tets": plan.mesh.num_tets,
              "coupling": plan.coupling, "backend": plan.backend,
              "settings": dict(settings or {}), "root": root}
    if not root:
        return report
    with _stop_on_sigterm() as signals, signals.hold():   # complete: finish its last files
        final = stepper.output_fields()
        for hook in hooks:
            hook.finish(out, final, plot)
        atomic_write_text(out / "run.json", json.dumps(report, indent=2) + "\n")
        if plot:
            from netdsl.output.plots import plot_run
            from netdsl.output.reader import read_summary
            plot_run(out, read_summary(out), species_out)
    return report


def _loop(plan, stepper, series, summary, checkpoint, timer, show, hooks, species_out,
          weights, root, resume, first) -> None:
    """Step through the plan's times, writing every output time (closes the writers)."""
    with _stop_on_sigterm() as signals, series, summary:

        def write(n: int) -> None:
            t = float(plan.times[n])
            with signals.critical(), timer("output"):
                fields = stepper.output_fields()
                volume = stepper.mechanics.volume() if stepper.mechanics is not None \
                    else plan.mesh.volume()
                extra = {k: v for h in hooks for k, v in h.row(fields).items()}
                extra.update(stepper.summary_extremes())   # J/theta/trsig of the discrete solution
                row = summary_row(t, fields, volume, species_out, extra=extra or None,
                                  weights=weights)
                # everything computed first, so a kill that no handler can defer (SIGKILL)
                # falls between the two files' appends only in a short window
                series.write(t, fields)
                summary.write(row)
                checkpoint.save(stepper, n, write=root)
            show.show(t, stepper.newton_total, stepper.time_steps(),
                      final=n == len(plan.times) - 1)

        if not resume:
            stepper.start()
            write(0)
        for n in range(first, len(plan.times)):
            stepper.step(n)
            if n in plan.output_steps:
                stepper.at_output(n)
                write(n)
