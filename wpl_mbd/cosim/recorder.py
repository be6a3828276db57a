"""Records every output of every component at each communication point."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


class Recorder:
    """Column store of float samples; columns are "time_s" and "component.port"."""

    def __init__(self, columns: list[str], chunk: int = 4096) -> None:
        self.columns = ["time_s", *columns]
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._data = np.empty((chunk, len(self.columns)))
        self._n = 0

    def append(self, row: list[float]) -> None:
        if self._n == len(self._data):
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self._n] = row
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, column: str) -> np.ndarray:
        return self._data[: self._n, self._index[column]]

    def __contains__(self, column: str) -> bool:
        return column in self._index

    def as_array(self) -> np.ndarray:
        return self._data[: self._n]

    def write_csv(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(self.columns)
            writer.writerows(np.round(self.as_array(), 12).tolist())
        return path
