"""Run folders: one home for what a run writes, streamed as it goes and rebuilt on demand.

A run folder holds ``run.json`` (:mod:`.manifest`: command, resolved configuration and its
hash, versions, status ``running`` / ``finished`` / ``interrupted`` / ``failed``), per method
``timeseries-<method>.csv`` and ``iterations-<method>.jsonl`` (:mod:`.recording`, streamed by
:mod:`.stream`), and the results (metrics.json, figures, tables) written atomically
(:mod:`.atomic`) at the end or by ``wpl-mbd report DIR`` (:mod:`.results`).

The API a command needs::

    with RunSession.open(out, sys.argv, "scenario", config, inputs=[file]) as session:  # checks + lock
        run = run_method(scenario, "proposed", recording=session.recording("proposed"))
        session.method_done(run)
        metrics = session.close(run.error)           # results + final status; interrupts deferred

``RunFolder`` (:mod:`.folder`) alone checks and locks a folder; ``rebuild(folder)`` rebuilds
its results; ``interrupts_as_exceptions`` / ``deferred_interrupts`` (:mod:`.signals`) handle
SIGINT and SIGTERM. The low modules (atomic, stream, folder, manifest, signals, recording) import
nothing above ``wpl_mbd.assembly``; ``session`` and ``results`` write results with ``wpl_mbd.report``.
"""

from .atomic import write_json, write_text
from .folder import RunFolder
from .manifest import Manifest
from .recording import MethodRecording
from .signals import Interrupted, deferred_interrupts, interrupts_as_exceptions
from .stream import TimeseriesWriter, read_timeseries

__all__ = [
    "Interrupted",
    "Manifest",
    "MethodRecording",
    "RunFolder",
    "RunSession",
    "TimeseriesWriter",
    "deferred_interrupts",
    "interrupts_as_exceptions",
    "read_timeseries",
    "rebuild",
    "write_json",
    "write_text",
]


def __getattr__(name: str):  # the two modules that sit above wpl_mbd.report load on first use
    if name == "RunSession":
        from .session import RunSession

        return RunSession
    if name == "rebuild":
        from .results import rebuild

        return rebuild
    raise AttributeError(name)
