"""Run a study: the cases not yet in its dataset, on the chosen executor, reporting cases done.

Each finished case is written to the dataset at once, so a study interrupted at any point
resumes with the cases that are missing. SIGINT and SIGTERM are only recorded while the study
runs (``interrupts.SweepSignals``): the executor stops at its next check (a signal wakes it),
terminates the running cases (they are not recorded), and SweepInterrupted is raised once all is shut down.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..progress import Progress
from .cases import Study
from .dataset import Dataset
from .executors import DaskCluster, ProcessPerCase
from .interrupts import SweepSignals, checkpoint, sweep_signals


@dataclass
class SweepOutcome:
    total: int  # cases of the study
    skipped: int  # already in the dataset
    ran: int  # finished in this call
    failed: int  # of those, with an error
    out: Path


def make_executor(workers: int | None = None, scheduler: str | None = None) -> DaskCluster | ProcessPerCase:
    return DaskCluster(scheduler, workers) if scheduler else ProcessPerCase(workers)


def run_study(
    study: Study,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    limit: int | None = None,
    progress: bool | Progress = True,
    retry_failed: bool = False,
) -> SweepOutcome:
    """Run the study's missing cases (at most ``limit``) and append each to the dataset in ``out``.

    ``retry_failed``: the cases recorded as failed are removed first and run again. ``progress``: a
    :class:`~wpl_mbd.progress.Progress`, or whether to report on stderr."""
    with sweep_signals() as signals, signals.deferred():  # recorded, checked by the executor, raised at the end
        return _run(study, Path(out), workers, scheduler, limit, progress, retry_failed, signals)


def _run(
    study: Study,
    out: Path,
    workers: int | None,
    scheduler: str | None,
    limit: int | None,
    progress: bool | Progress,
    retry_failed: bool,
    signals: SweepSignals,
) -> SweepOutcome:
    data = Dataset(out, study)
    done = data.open()
    checkpoint("opened")
    if retry_failed:
        forgotten = data.forget_failed()
        data.log(f"retry: {len(forgotten)} failed case(s) removed: {' '.join(sorted(forgotten))}")
        done -= forgotten
    todo = [c for c in study.cases if c["case_id"] not in done]
    if limit is not None:
        todo = todo[:limit]
    executor = make_executor(workers, scheduler)
    checkpoint("executor")
    counts = {"ran": 0, "failed": 0}
    data.log(f"session: {len(done)} done, {len(todo)} to run on {executor.describe()}")
    with Progress.of(progress).counter(len(done) + len(todo), study.name, "case", initial=len(done)) as bar:

        def on_start(case: dict) -> None:
            data.log(f"start {case['case_id']}")

        def on_done(case: dict, result: dict) -> None:
            checkpoint("write")
            data.write(case, result)
            checkpoint("written")
            data.log(f"done {case['case_id']} {'failed' if result.get('error') else 'ok'}")
            counts["ran"] += 1
            counts["failed"] += bool(result.get("error"))
            bar.update(counts["failed"])

        if todo:
            executor.run(todo, str(study.file), on_start, on_done, signals)
    checkpoint("finished")
    return SweepOutcome(len(study.cases), len(done), counts["ran"], counts["failed"], out)
