"""One run into one folder, start to end: claim and lock the folder (``wpl_mbd.runs``), write run.json,
stream each method's record, and at the end write the results (:func:`.results.rebuild`, interrupts
deferred) and the final status."""

from __future__ import annotations

import sys
from contextlib import ExitStack
from pathlib import Path
from types import EllipsisType
from typing import Any

from ..assembly.run import MethodRun, failure_text
from ..errors import OutputError
from ..runs.folder import MANIFEST, RunFolder, start_claimed
from ..runs.manifest import Manifest, status_of
from ..runs.recording import MethodRecording
from ..runs.signals import deferred_interrupts, interrupts_as_exceptions
from .results import rebuild


class RunSession:
    """A claimed run folder with its manifest. Use as a context manager around the run.

    ``kind`` is ``scenario``, ``system`` or ``signals`` (see :mod:`wpl_mbd.runs.manifest`). Inside
    the ``with`` block SIGINT and SIGTERM raise ``Interrupted``; ``close(error)`` writes the
    results and the status; leaving the block without ``close`` (an exception) records the run as
    interrupted or failed and releases the lock.
    """

    def __init__(self, folder: RunFolder, manifest: Manifest) -> None:
        self.folder, self.manifest = folder, manifest
        self.path = folder.path
        self._stack = ExitStack()
        self._closed = False
        self._recordings: list[MethodRecording] = []
        self._watchdog = None

    @classmethod
    def open(cls, out: str | Path, command: list[str], kind: str, config: dict, **options: Any) -> RunSession:
        """Claim ``out`` and start the run (``runs.folder.start_claimed``, ``options`` its keyword options)."""
        folder, manifest = start_claimed(out, command, kind, config, **options)
        return cls(folder, manifest)

    def _key(self, method: str | None) -> str:
        return method or "signals"

    def recording(self, method: str | None) -> MethodRecording:
        """Where ``method``'s record streams (None: a run without a controller, ``timeseries.csv``)."""
        key = self._key(method)
        recording = MethodRecording(self.path, method, on_start=lambda entry: self.manifest.method(key, **entry))
        self._recordings.append(recording)
        return recording

    def method_done(self, run: MethodRun, method: str | None | EllipsisType = ...) -> None:
        """Note in run.json that ``run`` ended, with its steps and error (under ``method``; default: the run's)."""
        key = self._key(run.method if isinstance(method, EllipsisType) else method)
        self.manifest.method(key, steps=run.steps, error=run.error, done=True)

    def close(self, error: str | None = None) -> dict[str, dict]:
        """Write the results from the folder's files (interrupts deferred), then the final status."""
        self._closed = True
        if self._watchdog is not None:
            self._watchdog.clear()
        try:
            with deferred_interrupts():
                try:
                    metrics = rebuild(self.path, status=status_of(error))
                except OutputError as exc:
                    # the run's own error first (e.g. the time series that filled the disk), then this one
                    text = f"writing the results failed: {exc}" if error is None else f"{error}; then {exc}"
                    self._finish(text, text)
                    raise OutputError(text) from exc
                self._finish(error, error or "the run finished and its results are written")
            return metrics
        finally:
            self.folder.release()

    def _finish(self, error: str | None, what: str | None) -> None:
        """The final status in run.json; when it cannot be written, OutputError saying so after ``what``."""
        try:
            self.manifest.data["outputs"] = sorted(p.name for p in self.path.iterdir() if not p.name.startswith("."))
        except OSError:
            pass
        try:
            self.manifest.finish(error)
        except OutputError as exc:
            raise OutputError(f"{what}; {MANIFEST} could not be updated and still says running ({exc})") from exc

    def _stuck(self, signal_name: str) -> None:
        """A signal the main thread cannot take (stuck in a component's native call): keep what we can."""
        error = (
            f"interrupted ({signal_name}) while a component's call did not return (stuck in native code); "
            f"the results were not written: `wpl-mbd report {self.path}` rebuilds them from the record"
        )
        print(f"wpl-mbd: {error}", file=sys.stderr, flush=True)
        for recording in self._recordings:
            try:
                recording.flush()
            except Exception:
                pass
        try:
            self.manifest.finish(error)
        except Exception:
            pass
        self.folder.release()

    def __enter__(self) -> RunSession:
        self._watchdog = self._stack.enter_context(interrupts_as_exceptions(on_stuck=self._stuck))
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._stack.close()
        if self._closed:
            return
        self._closed = True
        try:
            if exc is not None:
                text = failure_text(exc)
                with deferred_interrupts():
                    try:
                        self.manifest.finish(text)
                    except OutputError:
                        pass
        finally:
            self.folder.release()
