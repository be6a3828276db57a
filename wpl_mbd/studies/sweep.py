"""Run a study: the cases not yet in its dataset, on the chosen executor, reporting cases done.

Each finished case is written to the dataset at once, so a study interrupted at any point
resumes with the cases that are missing. SIGINT and SIGTERM are only recorded while the study
runs (``interrupts.SweepSignals``): the executor stops at its next check (a signal wakes it),
terminates the running cases (they are not recorded), and SweepInterrupted is raised once all is shut down.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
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
    claim = nullcontext() if _claimed(out) else study_folder(study, out)  # the CLI claims before the set-up ends
    with claim, sweep_signals() as signals, signals.deferred():  # recorded, checked by the executor, raised at the end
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


# ---------------------------------------------------------------------- the study's folder
def study_files(study: Study) -> list[str]:
    """The files a sweep of ``study`` may write, listed in run.json when it starts: its dataset's, and the
    summary's (``summary.write_summary``: also when it runs after ``run_study``, outside the claim)."""
    names = ["study.json", "log.txt", "summary.md"]
    keys = [k for f in study.factors for k in f.keys]
    names += ["figures/vs-" + k.replace(".", "_").replace(":", "_") + ".png" for k in keys]
    names += ["figures/vs-lambda_K.png", "figures/analysis-map.png", "figures/repetitions.png"]
    names += [f"cases/case-{c['case_id']}.parquet" for c in study.cases]
    if study.spec.study.timeseries:
        names += [f"timeseries/case-{c['case_id']}.parquet" for c in study.cases]
    return names


def _claimed(out: str | Path) -> bool:
    """Whether this process holds ``out`` already (``study_folder``)."""
    import os

    from ..runs.folder import owner_of

    folder = owner_of(Path(out) / "study.json")
    return folder is not None and os.path.abspath(folder.path) == os.path.abspath(out)


@contextmanager
def study_folder(
    study: Study, out: str | Path, command: list[str] | None = None, overwrite: bool = False
) -> Iterator[object]:
    """``out`` claimed for a sweep of ``study`` (runs.folder: checks, the lock naming its holder, run.json
    listing the study's files before they are written). The same study's folder is taken up again
    (resume); another study's, or another command's run, is refused unless ``overwrite`` (then its listed
    files are removed first). When the block ends: the status (finished, interrupted or failed), the release."""
    from ..runs.folder import MANIFEST, RunFolder, finishing, say_cleared
    from ..runs.manifest import Manifest

    command = command or ["wpl-mbd", "sweep", str(study.file)]

    def same_study(previous: dict) -> bool:
        return (
            previous.get("kind") == "study" and (previous.get("config") or {}).get("fingerprint") == study.fingerprint
        )

    folder = RunFolder.claim(
        out, command, overwrite=overwrite, resume=same_study, legacy=lambda files: _legacy(Path(out), files)
    )
    try:
        if folder.previous is not None and (folder.path / MANIFEST).is_file():  # the same study: resumed
            folder.manifest = manifest = Manifest(folder.path, folder.previous)
            manifest.resume(command)
        else:
            config = {
                "study": study.name,
                "study_file": str(study.file),
                "fingerprint": study.fingerprint,
                "cases": len(study.cases),
            }
            folder.own(*(folder.previous or {}).get("files", []))  # a folder from before run.json listed files
            manifest = folder.start("study", config, inputs=[study.file])
            say_cleared(folder)
        manifest.own(study_files(study))
    except BaseException:
        folder.release()
        raise
    with finishing(folder, manifest):
        yield folder


_LEGACY = (
    r"study\.json",
    r"log\.txt",
    r"summary\.md",
    r"(cases|timeseries)/case-[^/]+\.parquet",
    r"figures/[^/]+\.png",
)


def _legacy(out: Path, files: list[str]) -> dict | None:
    """A study folder written before run.json listed files (study.json, cases/, ...): what its run.json
    would have been (kind, fingerprint, the files), or None when it holds anything else."""
    import re

    if "study.json" not in files:
        return None
    pattern = re.compile("|".join(_LEGACY) + r"|(.*/)?\.[^/]*tmp[^/]*")
    if not all(pattern.fullmatch(f) for f in files):
        return None
    try:
        info = json.loads((out / "study.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict):
        return None
    return {
        "kind": "study",
        "command": ["wpl-mbd", "sweep", str(info.get("study_file"))],
        "config": {"fingerprint": info.get("fingerprint")},
        "status": "?",
        "files": files,
    }
