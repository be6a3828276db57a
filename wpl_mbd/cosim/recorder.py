"""Records every output of every component at each communication point.

In memory by default. With :meth:`Recorder.stream_to` the rows go to a writer instead (e.g.
``wpl_mbd.runs.stream.TimeseriesWriter``: appended to a file as the run goes), so the recorder
keeps none of them; reading a column then reads the written rows back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


class Recorder:
    """Samples of float signals; columns are "time_s" and "component.port".

    ``step_s``: the recording period the run states (the master's ``record_every`` x its base
    step), None when not stated."""

    def __init__(self, columns: list[str], step_s: float | None = None) -> None:
        self.step_s = step_s
        self.columns = ["time_s", *columns]
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._rows: list[list[float]] = []
        self._array: np.ndarray | None = None
        self._sink = None
        self._count = 0

    def stream_to(self, sink) -> None:
        """Send every later row to ``sink`` (``append(row)``, ``flush()``, ``read() -> array``) instead of memory."""
        if self._rows:
            raise ValueError("stream_to must be called before the first row")
        self._sink = sink

    @property
    def sink(self):
        return self._sink

    def append(self, t: float, values: list[float]) -> None:
        values.insert(0, t)
        self._count += 1
        self._array = None
        if self._sink is not None:
            self._sink.append(values)
        else:
            self._rows.append(values)

    def flush(self) -> None:
        """Hand buffered rows to the sink's file (nothing to do in memory)."""
        if self._sink is not None:
            self._sink.flush()

    def __len__(self) -> int:
        return self._count

    def as_array(self) -> np.ndarray:
        if self._array is None:
            if self._sink is not None:
                self._array = self._sink.read().reshape(-1, len(self.columns))
            else:
                self._array = np.array(self._rows, dtype=float).reshape(len(self._rows), len(self.columns))
        return self._array

    def __getitem__(self, column: str) -> np.ndarray:
        return self.as_array()[:, self._index[column]]

    def __contains__(self, column: str) -> bool:
        return column in self._index

    @classmethod
    def from_array(cls, columns: list[str], array: np.ndarray) -> Recorder:
        """A read-only recorder of rows read back from a file (``columns`` starts with "time_s")."""
        if not columns or columns[0] != "time_s":
            raise ValueError(f"the first column must be 'time_s', not {columns[:1]}")
        rec = cls(list(columns[1:]))
        rec._array = np.asarray(array, dtype=float).reshape(-1, len(rec.columns))
        rec._count = len(rec._array)
        return rec

    def write_csv(self, path: Path) -> Path:
        """CSV with a header row; values with 12 significant digits."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(path, self.as_array(), fmt="%.12g", delimiter=",", header=",".join(self.columns), comments="")
        return path
