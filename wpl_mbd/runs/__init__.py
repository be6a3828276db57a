"""Run folders: the storage of a run, streamed as it goes and read back whole.

A run folder holds ``run.json`` (:mod:`.manifest`: command, resolved configuration and its
hash, versions, status ``running`` / ``finished`` / ``interrupted`` / ``failed``), per method
``timeseries-<method>.csv`` and ``iterations-<method>.jsonl`` (:mod:`.recording`, streamed by
:mod:`.stream`), and the results (metrics.json, figures, tables), replaced atomically
(:mod:`.atomic`). The results are computed and written by ``wpl_mbd.report`` (one layer up:
``report.results.rebuild(folder)``, ``report.session.RunSession`` for a run start to end)::

    with RunSession.open(out, sys.argv, "scenario", config, inputs=[file]) as session:  # checks + lock
        run = run_method(scenario, "proposed", recording=session.recording("proposed"))
        session.method_done(run)
        metrics = session.close(run.error)           # results + final status; interrupts deferred

``RunFolder`` (:mod:`.folder`) checks and locks a folder, lists in run.json every file the run writes
before it is written (``files``: what ``--overwrite`` may remove, and all it may remove), and keeps a
reserve of disk space for the results; ``claimed_run`` is a command's run into a folder start to end,
``RunFile`` one output file (``export-ssp``); ``interrupts_as_exceptions`` /
``deferred_interrupts`` (:mod:`.signals`) handle SIGINT and SIGTERM. Nothing here imports
``wpl_mbd.report`` (docs/architecture.md, "Layers").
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
    "TimeseriesWriter",
    "deferred_interrupts",
    "interrupts_as_exceptions",
    "read_timeseries",
    "write_json",
    "write_text",
]
