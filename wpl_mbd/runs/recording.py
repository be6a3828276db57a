"""One method's record in a run folder, streamed as the run goes and read back whole.

``timeseries-<method>.csv``: every recorded sample (``wpl_mbd.runs.stream.TimeseriesWriter``);
``iterations-<method>.jsonl``: one line per finished iteration (the learner's summary and the
iteration's time span), written at the iteration boundary together with a flush of the time
series. ``load_method_run`` turns both back into a :class:`~wpl_mbd.assembly.MethodRun`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..components.controller import IterationRecord
from ..errors import OutputError
from ..learning.methods import IterationSummary
from .signals import critical
from .stream import JsonLines, TimeseriesWriter, read_json_lines, read_timeseries

if TYPE_CHECKING:
    from ..cosim.recorder import Recorder


def timeseries_name(method: str | None) -> str:
    return f"timeseries-{method}.csv" if method else "timeseries.csv"


def iterations_name(method: str) -> str:
    return f"iterations-{method}.jsonl"


def record_to_json(record: IterationRecord) -> dict:
    s = record.summary
    return {
        "iteration": int(s.iteration),
        "t_start_s": float(record.t_start_s),
        "t_end_s": float(record.t_end_s),
        "force_function_N": float(s.force_function_N),
        "waypoints_added": int(s.waypoints_added),
        "waypoints_moved": int(s.waypoints_moved),
        "waypoints": np.asarray(s.waypoints).tolist(),
        "waypoints_star": np.asarray(s.waypoints_star).tolist(),
        "forces": np.asarray(s.forces).tolist(),
        "next_waypoints": np.asarray(s.next_waypoints).tolist(),
    }


def record_from_json(d: dict) -> IterationRecord:
    summary = IterationSummary(
        d["iteration"],
        np.array(d["waypoints"]),
        np.array(d["waypoints_star"]),
        np.array(d["forces"]),
        d["force_function_N"],
        d["waypoints_added"],
        d["waypoints_moved"],
        np.array(d["next_waypoints"]),
    )
    return IterationRecord(summary, d["t_start_s"], d["t_end_s"])


class MethodRecording:
    """Streams one method's samples and iteration records into ``folder``.

    ``on_start(entry)`` is called once the columns are known, with the manifest entry of the
    method (its file names and the hand's force and position columns)."""

    def __init__(self, folder: str | Path, method: str | None, on_start=None) -> None:
        self.folder, self.method, self.on_start = Path(folder), method, on_start
        self._writer: TimeseriesWriter | None = None
        self._iterations: JsonLines | None = None
        self._recorder: Recorder | None = None
        self.written = 0  # iteration records written

    def attach(self, recorder: Recorder, force_columns=(), position_columns=()) -> None:
        """Stream ``recorder``'s rows to the time-series file from now on."""
        self._writer = TimeseriesWriter(self.folder / timeseries_name(self.method), recorder.columns)
        recorder.stream_to(self._writer)
        self._recorder = recorder
        entry = {
            "timeseries": timeseries_name(self.method),
            "force_columns": list(force_columns),
            "position_columns": list(position_columns),
        }
        if self.method:
            self._iterations = JsonLines(self.folder / iterations_name(self.method))
            entry["iterations"] = iterations_name(self.method)
        if self.on_start is not None:
            self.on_start(entry)

    def iteration(self, record: IterationRecord) -> None:
        """An iteration ended: flush the time series, then append its record (an interrupt waits for both)."""
        assert self._recorder is not None and self._iterations is not None, "attach() a method's recorder first"
        with critical():
            self._recorder.flush()
            self._iterations.append(record_to_json(record))
            self.written += 1

    def flush(self) -> None:
        """Write the buffered samples now."""
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Flush and close both files (every error but the first is dropped)."""
        first = None
        for f in (self._writer, self._iterations):
            if f is None:
                continue
            try:
                f.close()
            except Exception as exc:
                first = first or exc
        if first is not None:
            raise first


RECORD_NUMBERS = ("t_start_s", "t_end_s", "force_function_N")
RECORD_COUNTS = ("iteration", "waypoints_added", "waypoints_moved")
RECORD_POINTS = ("waypoints", "waypoints_star", "forces", "next_waypoints")


def record_problem(d: dict) -> str | None:
    """Why ``d`` (a parsed line of ``iterations-<method>.jsonl``) is not an iteration record, or None."""
    for key in (*RECORD_COUNTS, *RECORD_NUMBERS, *RECORD_POINTS):
        if key not in d:
            return f'no "{key}"'
        value = d[key]
        if key in RECORD_COUNTS:
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                return f'"{key}" = {value!r} is not a whole number >= 0'
        elif key in RECORD_NUMBERS:
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                return f'"{key}" = {value!r} is not a number'
        else:
            try:
                ok = isinstance(value, list) and (not value or np.asarray(value, dtype=float).ndim == 2)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                return f'"{key}" is not a list of points (lists of numbers of one length)'
    return None


def load_method_run(folder: str | Path, method: str | None, entry: dict):
    """The MethodRun recorded in ``folder`` for ``method`` (rows up to the last flush); OutputError (one
    line naming the file, and the line in it) for a file missing or not as the run writes it."""
    from ..assembly.run import MethodRun
    from ..cosim.recorder import Recorder
    from .folder import MANIFEST

    folder = Path(folder)
    whose = f"method {method}'s" if method else "the run's"
    manifest = folder / MANIFEST
    for key in ("force_columns", "position_columns"):
        names = entry.get(key) or []
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise OutputError(f'{manifest}: "methods" ... "{key}" of {whose} record is not a list of column names')
    for key, kind, what in (("steps", int, "a whole number"), ("error", str, "a text")):
        if entry.get(key) is not None and not isinstance(entry[key], kind):
            raise OutputError(f'{manifest}: "methods" ... "{key}" of {whose} record is not {what} or null')
    path = folder / entry["timeseries"]
    if not path.exists():
        raise OutputError(f"{path}: missing ({MANIFEST} lists it as {whose} time series; nothing to rebuild from)")
    columns, rows = read_timeseries(path)
    for key in ("force_columns", "position_columns"):
        absent = [n for n in entry.get(key) or [] if n not in columns]
        if absent:
            raise OutputError(
                f"{path}, line 1: no column {absent[0]} in the header ({MANIFEST} names it in {whose} {key})"
            )
    records = []
    if entry.get("iterations"):
        lines = folder / entry["iterations"]
        if not lines.exists():
            raise OutputError(f"{lines}: missing ({MANIFEST} lists it as {whose} iteration records)")
        for number, d in enumerate(read_json_lines(lines), 1):
            problem = record_problem(d)
            if problem is not None:
                raise OutputError(
                    f"{lines}, line {number}: not an iteration record: {problem}; a record has "
                    f"{', '.join((*RECORD_COUNTS, *RECORD_NUMBERS, *RECORD_POINTS))}"
                )
            records.append(record_from_json(d))
    run = MethodRun(
        method or "none",
        Recorder.from_array(columns, rows),
        records,
        int(entry.get("steps") or len(rows)),
        entry.get("error"),
        tuple(entry.get("force_columns") or ()),
    )
    if entry.get("position_columns"):
        run.position_columns = tuple(entry["position_columns"])
    return run
