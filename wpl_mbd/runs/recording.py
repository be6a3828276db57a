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


def load_method_run(folder: str | Path, method: str | None, entry: dict):
    """The MethodRun recorded in ``folder`` for ``method`` (rows up to the last flush)."""
    from ..assembly.run import MethodRun
    from ..cosim.recorder import Recorder

    folder = Path(folder)
    columns, rows = read_timeseries(folder / entry["timeseries"])
    records = (
        [record_from_json(d) for d in read_json_lines(folder / entry["iterations"])] if entry.get("iterations") else []
    )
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
