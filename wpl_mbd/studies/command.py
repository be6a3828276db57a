"""``wpl-mbd sweep`` (and ``simulate SYSTEM --users K``): set-up, run, summary, one exit status.

The whole command runs under one :func:`~wpl_mbd.studies.interrupts.sweep_signals`: a SIGINT
or SIGTERM at any moment of it (set-up, pool start, cases running, a case being written, the
summary, the pool's shutdown and its finalizers) ends it with one line on stderr and exit
status 130, the dataset holding every case finished before (each file whole).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from .interrupts import EXIT_INTERRUPTED, SweepSignals, checkpoint, interrupted_message, sweep_signals

if TYPE_CHECKING:  # imported by the set-up, inside the command's signal handling (a Ctrl-C there is an interrupt)
    from ..progress import Progress
    from .cases import Study

#: What a sweep runs: () -> (the expanded study, its output folder), or None to stop there (exit 0).
SetUp = Callable[[], "tuple[Study, Path] | None"]


def sweep_command(
    setup: SetUp,
    workers: int | None = None,
    scheduler: str | None = None,
    limit: int | None = None,
    progress: bool | Progress = True,
    retry_failed: bool = False,
    overwrite: bool = False,
    command: list[str] | None = None,
) -> int:
    """Run ``setup`` (validation, expansion, budgets), the study's missing cases and its summary;
    the exit status: 0, 1 when a case failed, 130 when interrupted (SIGINT or SIGTERM). The output
    folder is claimed from the set-up's end to the summary's (``sweep.study_folder``: ``command``
    holds its lock; ``overwrite`` clears another study's or another run's files first)."""
    with sweep_signals() as signals:
        where: dict = {"summarize": _summarize_command(command)}
        try:
            checkpoint("setup")
            prepared = setup()
            if prepared is None:
                return 0
            where["study"], where["out"] = study, out = prepared
            checkpoint("expanded")
            from .sweep import study_folder

            with study_folder(study, out, command, overwrite):
                return _run_and_summarize(study, out, workers, scheduler, limit, progress, retry_failed, signals, where)
        except KeyboardInterrupt as exc:
            return _interrupted(signals, exc, where)
        except Exception as exc:
            if not signals.requested:
                raise
            return _interrupted(signals, exc, where)  # the interrupt came first or caused it: it is the outcome


def _run_and_summarize(
    study: Study,
    out: Path,
    workers: int | None,
    scheduler: str | None,
    limit: int | None,
    progress: bool | Progress,
    retry_failed: bool,
    signals: SweepSignals,
    where: dict,
) -> int:
    from .summary import write_summary
    from .sweep import run_study

    outcome = run_study(
        study, out, workers=workers, scheduler=scheduler, limit=limit, progress=progress, retry_failed=retry_failed
    )
    where["summary"] = "started"  # an interrupt from here on leaves summary.md missing or out of date
    checkpoint("summary")
    path = write_summary(study, out)
    where["summary"] = "written"
    checkpoint("summary-written")
    line = (
        f"{study.name}: {outcome.total} cases, {outcome.skipped} already done, {outcome.ran} run now, "
        f"{outcome.failed} of them failed; dataset {out / 'cases'}, summary {path}"
    )
    checkpoint("final")
    signals.check()  # a signal whose exception was lost on the way (inside a finalizer) ends it here
    print(line, flush=True)
    return 1 if outcome.failed else 0


def _summarize_command(command: list[str] | None) -> str | None:
    """The command that writes the summary of ``command``'s folder (``command`` with ``--summarize``, quoted);
    None when ``command`` is not a sweep."""
    import shlex

    if not command or len(command) < 2 or command[1] != "sweep":
        return None
    return f"`{shlex.join([*command, *([] if '--summarize' in command else ['--summarize'])])}`"


def _interrupted(signals: SweepSignals, exc: BaseException, where: dict) -> int:
    """Print the one line of an interrupted sweep; its exit status. Signals from here on are only recorded."""
    from .dataset import Dataset

    with signals.deferred(check=False):
        signals.handled = True
        study, out = where.get("study"), where.get("out")
        if study is None or out is None:
            text = "during the set-up, before any case ran; nothing was written"
        else:
            done = len(Dataset(out, study).done())
            text = f"{done} of {len(study.cases)} cases are in {out / 'cases'}; run the same command to resume"
            if where.get("summary") == "started":  # the cases are done, their summary is not
                again = where.get("summarize") or "the same command"
                text = (
                    f"{done} of {len(study.cases)} cases are in {out / 'cases'}, but {out / 'summary.md'} was not "
                    f"written (or is not up to date): {again} writes it"
                )
        name = signals.signal_name or getattr(exc, "signal_name", None)
        print(interrupted_message(name, text), file=sys.stderr, flush=True)
    return EXIT_INTERRUPTED
