"""The run manager: drives a `GrowthStepper` through a plan's times and owns the run folder.

It writes the time series (``fields.xdmf`` + ``fields.h5``), ``summary.csv`` and the geometry's
measures (`netdsl.output.tube` for the built-in tube) at every output time, a checkpoint after
each (``checkpoint.npz``, `netdsl.driver.checkpoint`; ``resume=True`` continues from it),
``run.json`` at the end, and shows progress. Under MPI every rank steps; only the backend's
root rank writes files.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from netdsl.backend import get_backend
from netdsl.driver.checkpoint import Checkpoint
from netdsl.driver.stepper import GrowthStepper
from netdsl.driver.timing import Progress, Timer
from netdsl.errors import Interrupted, NetdslError
from netdsl.output.tube import measures_for
from netdsl.output.writers import (SummaryWriter, TimeSeriesWriter, atomic_write_text,
                                   prepare_folder, summary_columns, summary_row)
from netdsl.scene.plan import Plan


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
    out = Path(out_dir)
    checkpoint = Checkpoint(out / "checkpoint.npz", plan)
    _prepare(out, backend.is_root, checkpoint, resume, overwrite)
    if describe and backend.is_root:
        print(plan.describe(), file=sys.stderr)
    reports = _Reports(plan, out, checkpoint, backend.is_root, settings)
    stepper = GrowthStepper(plan, backend, reports.timer)
    outputs = _Outputs(plan, out, stepper, checkpoint, reports.timer, backend.is_root,
                       progress)
    first = outputs.open(resume)
    try:
        outputs.loop(first, fresh=not resume)
    except Interrupted as err:
        reports.partial("interrupted", err, stepper, outputs.series)
        raise
    except NetdslError as err:
        reports.partial("failed", err, stepper, outputs.series)
        raise
    report = reports.completed(stepper)
    if backend.is_root:
        outputs.finish(report, plot)
    return report


def _prepare(out: Path, root: bool, checkpoint: Checkpoint, resume: bool,
             overwrite: bool) -> None:
    """Check the checkpoint to resume from, or refuse (``overwrite=False``) or clear an earlier
    run's results; then create the folder."""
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


class _Reports:
    """``run.json``: the report of a completed run, or of one that stopped."""

    def __init__(self, plan: Plan, out: Path, checkpoint: Checkpoint, root: bool,
                 settings: dict | None):
        self.plan, self.out, self.checkpoint, self.root = plan, out, checkpoint, root
        self.settings = dict(settings or {})
        self.started, self.timer = time.perf_counter(), Timer()

    def _timings(self) -> dict:
        timings = dict(self.timer.seconds)
        timings["total"] = time.perf_counter() - self.started
        return timings

    def partial(self, status: str, err: Exception, stepper: GrowthStepper, series) -> None:
        """Write the report of a run that stopped: `status` "interrupted" or "failed", the
        error's first line, the last output time the checkpoint (else the series) holds."""
        if not self.root:
            return
        plan, checkpoint = self.plan, self.checkpoint
        written = [float(t) for t in getattr(series, "times", [])]
        try:
            written = [float(plan.times[int(checkpoint.check()["step"])])]
        except NetdslError:
            pass                   # no checkpoint yet: the series' times
        report = {"status": status, "message": str(err).splitlines()[0] if str(err) else "",
                  "last_output_time": written[-1] if written else None,
                  "timings_s": self._timings(), "newton_iterations": stepper.newton_total,
                  "backend": plan.backend, "settings": self.settings}
        if status == "interrupted" and checkpoint.path.exists():
            report["resume"] = (f"netdsl simulate {plan.scene.path} --out {self.out} --resume "
                                "(with the same --set options)")
        try:
            atomic_write_text(self.out / "run.json", json.dumps(report, indent=2) + "\n")
        except NetdslError:
            pass

    def completed(self, stepper: GrowthStepper) -> dict:
        """The report of a completed run (written by `_Outputs.finish`)."""
        plan = self.plan
        return {"status": "completed", "timings_s": self._timings(),
                "newton_iterations": stepper.newton_total, "time_steps": stepper.time_steps(),
                "vertices": plan.mesh.num_vertices, "tets": plan.mesh.num_tets,
                "coupling": plan.coupling, "backend": plan.backend,
                "settings": self.settings, "root": self.root}


class _Outputs:
    """What a run writes at its output times: the time series, the summary (with the
    geometry's measures, `hooks`), the checkpoint, the progress line; the writers stand in
    on MPI ranks other than the root."""

    def __init__(self, plan: Plan, out: Path, stepper: GrowthStepper, checkpoint: Checkpoint,
                 timer: Timer, root: bool, progress: bool):
        self.plan, self.out, self.stepper, self.checkpoint = plan, out, stepper, checkpoint
        self.timer, self.root = timer, root
        self.show = Progress(plan.times[-1], progress and root)
        self.hooks = measures_for(plan.mesh) if plan.mechanics is not None else []
        self.species = stepper.names + plan.prescribed
        self.weights = plan.mesh.lumped_vertex_volumes()
        self.series = self.summary = _NullWriter()

    def open(self, resume: bool) -> int:
        """Restore the stepper from the checkpoint (`resume`) and open the writers (appending
        after the checkpoint's time); returns the first step to take."""
        first, resume_until = 1, None
        if resume:
            done = self.checkpoint.load(self.stepper)
            first, resume_until = done + 1, float(self.plan.times[done])
            print(f"resuming after t = {resume_until:g} year", file=sys.stderr)
        if not self.root:
            return first
        columns = summary_columns(self.species, [c for h in self.hooks for c in h.columns])
        self.series = TimeSeriesWriter(self.out, self.plan.mesh, resume_until=resume_until)
        self.summary = SummaryWriter(self.out / "summary.csv", columns,
                                     resume_until=resume_until)
        return first

    def loop(self, first: int, fresh: bool) -> None:
        """Step through the plan's times from times[first], writing every output time (a
        `fresh` run first its start at t = 0); closes the writers."""
        plan, stepper = self.plan, self.stepper
        with _stop_on_sigterm() as signals, self.series, self.summary:
            if fresh:
                stepper.start()
                self._write(0, signals)
            for n in range(first, len(plan.times)):
                stepper.step(n)
                if n in plan.output_steps:
                    stepper.at_output(n)
                    self._write(n, signals)

    def _write(self, n: int, signals: _Signals) -> None:
        plan, stepper = self.plan, self.stepper
        t = float(plan.times[n])
        with signals.critical(), self.timer("output"):
            fields = stepper.output_fields()
            extra = {k: v for h in self.hooks for k, v in h.row(fields).items()}
            extra.update(stepper.summary_extremes())   # J/theta/trsig of the discrete solution
            row = summary_row(t, fields, stepper.volume(), self.species, extra=extra or None,
                              weights=self.weights)
            # everything computed first, so a kill that no handler can defer (SIGKILL)
            # falls between the two files' appends only in a short window
            self.series.write(t, fields)
            self.summary.write(row)
            self.checkpoint.save(stepper, n, write=self.root)
        self.show.show(t, stepper.newton_total, stepper.time_steps(),
                       final=n == len(plan.times) - 1)

    def finish(self, report: dict, plot: bool) -> None:
        """The last files of a completed run: the measures' tables, ``run.json``, the plots."""
        with _stop_on_sigterm() as signals, signals.hold():   # complete: finish its last files
            final = self.stepper.output_fields()
            for hook in self.hooks:
                hook.finish(self.out, final, plot)
            atomic_write_text(self.out / "run.json", json.dumps(report, indent=2) + "\n")
            if plot:
                from netdsl.output.plots import plot_run
                from netdsl.output.reader import read_summary
                plot_run(self.out, read_summary(self.out), self.species)
