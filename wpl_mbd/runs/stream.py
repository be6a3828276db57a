"""Append-only files a reader can open at any moment, even after the writer was killed.

``TimeseriesWriter``: a CSV time series (header row, one row per sample, shortest exact float
text, ``nan``/``inf`` as such). Rows wait in a buffer of at most ``max_rows`` and are written
as whole lines when it is full, when ``flush_s`` has passed since the last write, and on
``flush()`` (the run calls it at every iteration boundary). Memory is bounded by the buffer.
Each buffered row is also handed to the operating system at once, as raw float64 bytes, in
``<csv>.unflushed`` (emptied at every CSV write, removed on close): a process that dies
without a chance to flush (SIGKILL, a segfault or ``exit()`` inside an FMU) loses no recorded
sample, and ``recover_unflushed`` (run by ``wpl-mbd report``) moves those rows into the CSV.
``read_timeseries`` reads every complete line, and the unflushed rows after them; a torn last
line (a kill during a write) is left out, anything else the writer does not write (a header not
beginning with ``time_s``, a line of another width, a cell that is not a number) is an OutputError
naming the file and the line; ``read_json_lines`` alike. ``JsonLines``: one JSON object per
line, written and flushed one by one.
Both list their files in the run.json of the folder they are in before creating them
(``runs.folder.note_written``); a write that finds the disk full names its file and gives the
folder's reserve back for the results (``note_disk_full``).
"""

from __future__ import annotations

import errno
import io
import json
import os
import time
from pathlib import Path

import numpy as np

from ..errors import OutputError
from .folder import note_disk_full, note_written
from .signals import critical

FLUSH_S = 1.0
MAX_ROWS = 4096
UNFLUSHED = ".unflushed"  # suffix of the raw rows not yet in the CSV


def unflushed_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    return path.with_name(path.name + UNFLUSHED)


def write_error(path: Path, exc: OSError, what: str = "", after: str = "") -> OutputError:
    """A failed write's one line, naming the file that could not be written (a full disk says so, and
    gives the run folder's reserve back, so the run's record can still be closed)."""
    note_disk_full(path, exc)
    full = " (the disk is full)" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else ""
    return OutputError(f"cannot write {path}{what}: {exc.strerror or exc}{full}{after}")


class TimeseriesWriter:
    """Rows of floats (the first column is ``time_s``) appended to a CSV file as the run goes."""

    def __init__(
        self, path: str | os.PathLike, columns: list[str], flush_s: float = FLUSH_S, max_rows: int = MAX_ROWS
    ) -> None:
        self.path, self.columns = Path(path), list(columns)
        self.flush_s, self.max_rows = float(flush_s), int(max_rows)
        self.rows = 0  # rows written to the file so far
        self._buffer: list[list[float]] = []
        self._failed: OutputError | None = None
        note_written(self.path, unflushed_path(self.path), growing=True)
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise write_error(self.path, exc) from exc
        try:
            _write_all(self._fd, (",".join(self.columns) + "\n").encode())
            self._tail = os.open(
                unflushed_path(self.path), os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND | os.O_CLOEXEC, 0o644
            )
        except OSError as exc:
            os.close(self._fd)
            raise write_error(self.path, exc) from exc
        self._closed = False
        self._last = time.monotonic()

    def append(self, row: list[float]) -> None:
        """Buffer one row (``len(row) == len(columns)``), hand its bytes to the OS; writes the CSV when due."""
        self._buffer.append(row)
        if self._failed is None:
            try:
                _write_all(self._tail, np.asarray(row, dtype=np.float64).tobytes())
            except OSError as exc:
                self._failed = self._error(exc, f" (its rows not yet in it, {unflushed_path(self.path).name})")
                raise self._failed from exc
        if len(self._buffer) >= self.max_rows or time.monotonic() - self._last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as whole lines and hand them to the operating system."""
        self._last = time.monotonic()
        if self._failed is not None:
            raise self._failed
        if not self._buffer:
            return
        with critical():  # an interrupt waits until the rows are in the file and out of the buffer
            rows, self._buffer = self._buffer, []
            data = _csv_lines(np.asarray(rows, dtype=float).reshape(len(rows), len(self.columns)))
            try:
                _write_all(self._fd, data)
                os.ftruncate(self._tail, 0)  # those rows are in the CSV now (a crash in between: read dedups)
            except OSError as exc:
                self._failed = self._error(exc, "")
                raise self._failed from exc
            self.rows += len(rows)

    def _error(self, exc: OSError, what: str) -> OutputError:
        """The failed write's one line, naming this time series; a full disk gives the folder's reserve back."""
        return write_error(self.path, exc, what, f"; {self.rows} rows were written before")

    def close(self) -> None:
        """Flush, fsync and close (safe to call twice, and after a failed write)."""
        if self._closed:
            return
        try:
            if self._failed is None:
                self.flush()
                os.fsync(self._fd)
        except OSError as exc:
            raise write_error(self.path, exc) from exc
        finally:
            self._closed = True
            try:
                os.close(self._fd)
            except OSError:
                pass
            try:
                os.close(self._tail)
                if self._failed is None:
                    os.unlink(unflushed_path(self.path))
            except OSError:
                pass

    def read(self) -> np.ndarray:
        """Everything written so far (the buffer is flushed first), as an (n, columns) array."""
        if not self._closed:
            self.flush()
        return read_timeseries(self.path)[1]


def _write_all(fd: int, data: bytes) -> None:
    """All of ``data`` to ``fd`` (a short write is continued; an error raises OSError)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _csv_lines(array: np.ndarray) -> bytes:
    import pyarrow as pa
    import pyarrow.csv as pc

    table = pa.Table.from_arrays(
        [pa.array(array[:, i]) for i in range(array.shape[1])], names=[str(i) for i in range(array.shape[1])]
    )
    out = io.BytesIO()
    pc.write_csv(table, out, pc.WriteOptions(include_header=False))
    return out.getvalue()


def _unflushed_rows(path: Path, columns: int, after_s: float | None) -> np.ndarray:
    """The whole raw rows of ``<csv>.unflushed`` whose time is after ``after_s`` (the CSV's last)."""
    tail = unflushed_path(path)
    if not tail.is_file():
        return np.empty((0, columns))
    raw = tail.read_bytes()
    n = len(raw) // (8 * columns)
    rows = np.frombuffer(raw[: n * 8 * columns], dtype=np.float64).reshape(n, columns)
    return rows if after_s is None else rows[rows[:, 0] > after_s]


def read_timeseries(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """The columns and the rows of every complete line of a time-series CSV, then its unflushed rows."""
    path = Path(path)
    columns, array = _read_csv(path)
    extra = _unflushed_rows(path, len(columns), float(array[-1, 0]) if len(array) else None)
    return columns, (np.vstack([array, extra]) if len(extra) else array)


def recover_unflushed(path: str | os.PathLike) -> int:
    """Move the unflushed rows of a dead writer into the CSV (whole lines); the number of rows moved."""
    from .folder import owner_of

    path = Path(path)
    tail = unflushed_path(path)
    if not tail.is_file():
        return 0
    folder = owner_of(path)
    if folder is not None and folder.disk_full is not None:  # the room left is for the results; readers find them
        return 0
    columns, array = _read_csv(path)
    extra = _unflushed_rows(path, len(columns), float(array[-1, 0]) if len(array) else None)
    data = path.read_bytes()
    try:
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)  # a torn last line goes
            fh.seek(0, os.SEEK_END)
            if len(extra):
                fh.write(_csv_lines(extra))
            fh.flush()
            os.fsync(fh.fileno())
        tail.unlink()
    except OSError as exc:
        raise write_error(path, exc) from exc
    return len(extra)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """The header and every complete line of a time-series CSV (a cut last line, a kill's, is left out);
    OutputError naming the file and the line for anything else our writer does not write."""
    import pyarrow as pa

    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise OutputError(f"{path}: no such time series (no such file)") from None
    except OSError as exc:
        raise OutputError(f"cannot read {path}: {exc.strerror or exc}") from exc
    end = data.rfind(b"\n")
    if end < 0:
        raise OutputError(f"{path}: no header line (an empty or torn time series)")
    header, _, body = data[: end + 1].partition(b"\n")
    columns = _header(path, header)
    if not body:
        return columns, np.empty((0, len(columns)))
    try:
        table = _parse_rows(body, columns)
    except pa.ArrowInvalid:
        raise OutputError(_bad_row(path, body, columns)) from None
    array = np.column_stack([table.column(i).to_numpy(zero_copy_only=False) for i in range(len(columns))])
    return columns, array.astype(float, copy=False)


HEADER_RULE = "a time series' header is time_s, then one column per recorded output, each named once"
ROW_RULE = (
    "each line after the header is one row of numbers (nan, inf allowed), only a last line cut by a kill is left out"
)


def _header(path: Path, header: bytes) -> list[str]:
    try:
        text = header.decode("utf-8")
    except UnicodeDecodeError:
        raise OutputError(f"{path}, line 1: the header is not UTF-8 text; {HEADER_RULE}") from None
    columns = text.split(",")
    seen: set[str] = set()
    for number, name in enumerate(columns, 1):
        if number == 1 and name != "time_s":
            problem = f"header {_quote(text)} does not begin with time_s"
        elif not name.strip():
            problem = f"column {number} of the header has no name"
        elif name in seen:
            problem = f"the header names column {_quote(name)} twice"
        else:
            seen.add(name)
            continue
        raise OutputError(f"{path}, line 1: {problem}; {HEADER_RULE}")
    return columns


def _parse_rows(body: bytes, columns: list[str]):
    """The rows as float64 columns: numbers, ``nan``, ``inf`` only (no empty cell, no quotes, no empty line)."""
    import pyarrow as pa
    import pyarrow.csv as pc

    return pc.read_csv(
        io.BytesIO(body),
        read_options=pc.ReadOptions(column_names=[str(i) for i in range(len(columns))]),
        parse_options=pc.ParseOptions(quote_char=False, ignore_empty_lines=False),
        convert_options=pc.ConvertOptions(
            column_types={str(i): pa.float64() for i in range(len(columns))},
            null_values=[],
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
        ),
    )


def _bad_row(path: Path, body: bytes, columns: list[str]) -> str:
    """The one-line message naming the first line of ``body`` (whole lines) that does not parse."""
    import pyarrow as pa

    ends = (np.flatnonzero(np.frombuffer(body, dtype=np.uint8) == 0x0A) + 1).tolist()  # where each line ends
    lo, hi = 0, len(ends) - 1  # the first bad line is in ends[lo..hi]: bisect on prefixes that parse
    while lo < hi:
        mid = (lo + hi) // 2
        try:
            _parse_rows(body[: ends[mid]], columns)
            lo = mid + 1
        except pa.ArrowInvalid:
            hi = mid
    line = body[ends[lo - 1] if lo else 0 : ends[lo] - 1]
    where = f"{path}, line {lo + 2}"  # the header is line 1
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        return f"{where}: not UTF-8 text; {ROW_RULE}"
    cells = text.split(",")
    if len(cells) != len(columns):
        fields = f"{len(cells)} field{'s' * (len(cells) != 1)}"
        return f"{where}: {_quote(text)} has {fields} where the header has {len(columns)}; {ROW_RULE}"
    for cell, column in zip(cells, columns):
        try:
            _parse_rows(cell.encode() + b"\n", ["x"])
        except pa.ArrowInvalid:
            return f"{where}, column {column}: {_quote(cell)} is not a number; {ROW_RULE}"
    return f"{where}: {_quote(text)} is not a row of numbers; {ROW_RULE}"


def _quote(text: str, limit: int = 60) -> str:
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


class JsonLines:
    """Objects appended one per line; each line is written and flushed on its own."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        note_written(self.path, growing=True)
        try:
            self._fh = open(self.path, "a", encoding="utf-8")
        except OSError as exc:
            raise write_error(self.path, exc) from exc

    def append(self, obj) -> None:
        line = json.dumps(obj, allow_nan=True) + "\n"
        with critical():
            try:
                self._fh.write(line)
                self._fh.flush()
            except OSError as exc:
                raise write_error(self.path, exc) from exc

    def close(self) -> None:
        if not self._fh.closed:
            try:
                os.fsync(self._fh.fileno())
            except OSError:
                pass
            self._fh.close()


def read_json_lines(path: str | os.PathLike) -> list:
    """Every complete line of a JsonLines file (a torn last line, a kill's, is left out); [] if there is none.

    OutputError naming the file and the line for a line that is not one JSON object."""
    path = Path(path)
    if not path.is_file():
        return []
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise OutputError(f"cannot read {path}: {exc.strerror or exc}") from exc
    rule = "each line is one JSON object, only a last line cut by a kill is left out"
    out = []
    for number, line in enumerate(data[: data.rfind(b"\n") + 1].split(b"\n")[:-1], 1):
        try:
            obj = json.loads(line.decode("utf-8"))
        except UnicodeDecodeError:
            raise OutputError(f"{path}, line {number}: not UTF-8 text; {rule}") from None
        except RecursionError:
            raise OutputError(f"{path}, line {number}: JSON nested too deeply; {rule}") from None
        except ValueError as exc:
            what = (
                "an empty line"
                if not line.strip()
                else f"not JSON: {getattr(exc, 'msg', exc)} at column {getattr(exc, 'colno', '?')}"
            )
            raise OutputError(f"{path}, line {number}: {what}; {rule}") from None
        if not isinstance(obj, dict):
            raise OutputError(f"{path}, line {number}: a JSON {_json_type(obj)}, not an object; {rule}")
        out.append(obj)
    return out


def _json_type(value) -> str:
    names = {list: "array", str: "string", bool: "boolean", int: "number", float: "number", type(None): "null"}
    return names.get(type(value), type(value).__name__)
