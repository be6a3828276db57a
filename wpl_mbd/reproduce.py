"""Run methods on a scenario, each streaming its record into a run session's folder.

The results (metrics.json, figures, comparison.md) are written by ``wpl_mbd.report``:
``RunSession.close`` from the folder, or ``report.results.write_results`` from the runs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .assembly import MethodRun, run_method
from .config.scenario import Scenario
from .progress import Progress

if TYPE_CHECKING:
    from .report.session import RunSession


def run_methods(
    scenario: Scenario,
    methods: tuple[str, ...],
    progress: bool | Progress = True,
    session: RunSession | None = None,
) -> dict[str, MethodRun]:
    """Run each method in turn; with ``session`` (``wpl_mbd.report.session.RunSession``) each method streams its
    record into the run folder as it goes, and after an interrupt the remaining methods are not started.
    ``progress``: a :class:`~wpl_mbd.progress.Progress`, or whether to report on stderr."""
    iterations = scenario.scenario.iterations
    runs: dict[str, MethodRun] = {}
    with Progress.of(progress).iterations(len(methods) * iterations, scenario.scenario.name) as bar:
        for name in methods:
            recording = session.recording(name) if session is not None else None
            runs[name] = run = run_method(scenario, name, progress=bar.run(name, iterations), recording=recording)
            if session is not None:
                session.method_done(run)
            if run.error and run.error.startswith("interrupted"):
                break
    return runs
