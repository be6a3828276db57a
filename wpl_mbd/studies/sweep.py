"""Run a study: the cases not yet in its dataset, on the chosen executor, with a progress bar.

Each finished case is written to the dataset at once (an interrupt is held off while it is
written), so a study interrupted at any point resumes with the cases that are missing.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .cases import Study
from .dataset import Dataset
from .executors import DaskCluster, ProcessPerCase


@dataclass
class SweepOutcome:
    total: int  # cases of the study
    skipped: int  # already in the dataset
    ran: int  # finished in this call
    failed: int  # of those, with an error
    out: Path


@contextmanager
def _deferred_interrupt():
    """Hold SIGINT while a case is written; raise it afterwards."""
    caught = []
    try:
        previous = signal.signal(signal.SIGINT, lambda *a: caught.append(a))
    except ValueError:  # not the main thread: nothing to defer
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            raise KeyboardInterrupt


@contextmanager
def _terminate_as_interrupt():
    """SIGTERM (a batch system ending the job, ``kill``) ends the study like Ctrl-C: running cases
    are terminated and nothing half-done is recorded."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def make_executor(workers: int | None = None, scheduler: str | None = None):
    return DaskCluster(scheduler, workers) if scheduler else ProcessPerCase(workers)


def run_study(
    study: Study,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    limit: int | None = None,
    progress: bool = True,
    retry_failed: bool = False,
) -> SweepOutcome:
    """Run the study's missing cases (at most ``limit``) and append each to the dataset in ``out``.

    ``retry_failed``: the cases recorded as failed are removed first and run again."""
    from tqdm import tqdm

    data = Dataset(Path(out), study)
    done = data.open()
    if retry_failed:
        forgotten = data.forget_failed()
        data.log(f"retry: {len(forgotten)} failed case(s) removed: {' '.join(sorted(forgotten))}")
        done -= forgotten
    todo = [c for c in study.cases if c["case_id"] not in done]
    if limit is not None:
        todo = todo[:limit]
    executor = make_executor(workers, scheduler)
    counts = {"ran": 0, "failed": 0}
    data.log(f"session: {len(done)} done, {len(todo)} to run on {executor.describe()}")
    with tqdm(
        total=len(done) + len(todo),
        initial=len(done),
        unit="case",
        desc=study.name,
        disable=not progress,
        smoothing=0.1,
    ) as bar:

        def on_start(case: dict) -> None:
            data.log(f"start {case['case_id']}")

        def on_done(case: dict, result: dict) -> None:
            with _deferred_interrupt():
                data.write(case, result)
                data.log(f"done {case['case_id']} {'failed' if result.get('error') else 'ok'}")
            counts["ran"] += 1
            counts["failed"] += bool(result.get("error"))
            bar.update(1)
            if counts["failed"]:
                bar.set_postfix(failed=counts["failed"])

        if todo:
            with _terminate_as_interrupt():
                executor.run(todo, str(study.file), on_start, on_done)
    return SweepOutcome(len(study.cases), len(done), counts["ran"], counts["failed"], Path(out))
