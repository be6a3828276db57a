"""Records every output of every component at each communication point."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class Recorder:
    """Samples of float signals; columns are "time_s" and "component.port"."""

    def __init__(self, columns: list[str]) -> None:
        self.columns = ["time_s", *columns]
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._rows: list[list[float]] = []
        self._array: np.ndarray | None = None

    def append(self, t: float, values: list[float]) -> None:
        values.insert(0, t)
        self._rows.append(values)
        self._array = None

    def __len__(self) -> int:
        return len(self._rows)

    def as_array(self) -> np.ndarray:
        if self._array is None:
            self._array = np.array(self._rows, dtype=float).reshape(len(self._rows), len(self.columns))
        return self._array

    def __getitem__(self, column: str) -> np.ndarray:
        return self.as_array()[:, self._index[column]]

    def __contains__(self, column: str) -> bool:
        return column in self._index

    def write_csv(self, path: Path) -> Path:
        """CSV with a header row; values with 12 significant digits."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(path, self.as_array(), fmt="%.12g", delimiter=",", header=",".join(self.columns), comments="")
        return path
