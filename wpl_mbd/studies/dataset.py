"""A study's results as one Parquet dataset: ``<out>/cases/case-<id>.parquet``, one file per case.

Each file is written under a temporary name starting with "." (which pyarrow.dataset skips)
and renamed into place, so a reader, a kill or a resume never sees half a case. One row per
kept iteration (a case with none has one row with a null ``iteration``); the case's
factors, seeds, error, convergence and analysis columns repeat on each row.

A case file is verified when the folder is opened (its Parquet footer read: this study's columns, at
least one row) and when the dataset is read: a damaged one (cut, emptied, changed) is moved aside to
``damaged/case-<id>.parquet.<UTC time>`` (listed in run.json), with one line on stderr, and its case
runs again.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .interrupts import checkpoint
from .spec import INTEGER_METRICS

CASE_COLUMNS = (
    ("case_id", pa.string()),
    ("case_index", pa.int64()),
    ("repetition", pa.int64()),
    ("method", pa.string()),
    ("status", pa.string()),
    ("error", pa.string()),
    ("steps", pa.int64()),
    ("wall_s", pa.float64()),
    ("converged_at_force_function_zero", pa.int64()),
    ("converged_at_mean_path_error", pa.int64()),
    ("analysis_lambda_m_per_N", pa.float64()),
    ("analysis_stiffness_N_per_m", pa.float64()),
    ("analysis_rho", pa.float64()),
    ("path_error_tolerance_m", pa.float64()),
)
_TYPES = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string()}


def _kind(values) -> str:
    kinds = {type(v) for v in values}
    return "bool" if kinds <= {bool} else "int" if kinds <= {int} else "float" if kinds <= {int, float} else "str"


def schema(study) -> pa.Schema:
    """The dataset's columns for ``study`` (the same for every case file)."""
    fields = [pa.field(n, t) for n, t in CASE_COLUMNS]
    for f in study.factors:
        for j, k in enumerate(f.keys):
            fields.append(pa.field(k, _TYPES[_kind([p[j] for p in f.points])]))
        if f.labels is not None:
            fields.append(pa.field("label:" + ",".join(f.keys), pa.string()))
    fields += [pa.field(k, pa.int64()) for k in study.spec.repetitions.seed_keys]
    fields += [pa.field(f"{k}@repetition", pa.float64()) for k in sorted(study.spec.repetitions.jitter)]
    fields.append(pa.field("iteration", pa.int64()))
    fields += [pa.field(m, pa.int64() if m in INTEGER_METRICS else pa.float64()) for m in study.spec.study.metrics]
    return pa.schema(fields)


def case_table(study, case: dict, result: dict) -> pa.Table:
    sch = schema(study)
    base = {
        "case_id": case["case_id"],
        "case_index": case["index"],
        "repetition": case["repetition"],
        "method": result.get("method"),
        "status": "failed" if result.get("error") else "ok",
        "error": result.get("error"),
        "steps": result.get("steps"),
        "wall_s": result.get("wall_s"),
        **{k: result.get(k) for k, _ in CASE_COLUMNS[8:]},
        **case["values"],
        **case["labels"],
        **case["seeds"],
        **case["jittered"],
    }
    rows = result.get("iterations") or [{}]
    per_iteration = {"iteration", *study.spec.study.metrics}
    cols: dict[str, list] = {f.name: [] for f in sch}
    for row in rows:
        for name in cols:
            cols[name].append(row.get(name) if name in per_iteration else base.get(name))
    return pa.Table.from_pydict(cols, schema=sch)


def _atomic_write(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    checkpoint("write-tmp")
    os.replace(tmp, path)


class Dataset:
    """The output folder of a study: ``study.json``, ``cases/``, ``timeseries/``, ``log.txt``."""

    def __init__(self, out: Path, study) -> None:
        self.out, self.study = Path(out), study
        self.cases_dir = self.out / "cases"
        self.timeseries_dir = self.out / "timeseries"

    def open(self) -> set[str]:
        """Create or reopen the folder; the ids of the cases already done. Another study's folder is an error."""
        self.cases_dir.mkdir(parents=True, exist_ok=True)
        meta = self.out / "study.json"
        info = {
            "name": self.study.name,
            "study_file": str(self.study.file),
            "fingerprint": self.study.fingerprint,
            "cases": len(self.study.cases),
        }
        if not self.check_recorded():
            tmp = meta.with_name(".study.json.tmp")
            tmp.write_text(json.dumps(info, indent=2))
            os.replace(tmp, meta)
        for folder in (self.cases_dir, self.timeseries_dir):  # writes a kill interrupted; their cases run again
            for stale in folder.glob(".*.tmp") if folder.is_dir() else ():
                stale.unlink()
        self.verify()
        return self.done()

    def check_recorded(self, required: bool = False) -> bool:
        """Whether ``out`` holds a study.json, and then that it is this study's (a one-line error otherwise:
        another study, or unreadable); ``required``: an error when there is none."""
        from ..errors import ConfigError, OutputError

        meta = self.out / "study.json"
        if self.out.exists() and not self.out.is_dir():
            raise OutputError(
                f"output folder {self.out} is a file, not a folder: give the folder of the study's results"
            )
        if not meta.is_file():
            if required:
                what = "no such folder" if not self.out.exists() else "no study.json in it"
                raise OutputError(
                    f"{self.out}: holds no results of a study ({what}); `wpl-mbd sweep {self.study.file} --out "
                    f"{self.out}` runs it"
                )
            return False
        try:
            old = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise OutputError(
                f"{meta}: unreadable ({getattr(exc, 'strerror', None) or exc}); give a new --out"
            ) from None
        old = old if isinstance(old, dict) else {}
        if old.get("fingerprint") != self.study.fingerprint:
            raise ConfigError(
                str(self.study.file),
                "--out",
                str(self.out),
                f"holds the results of another study or another version of this one "
                f"({old.get('name')}, fingerprint {old.get('fingerprint')}, this one "
                f"{self.study.fingerprint}); give a new --out",
            )
        return True

    def verify(self, then: str = "its case runs again") -> list[str]:
        """Move every damaged case file aside (:func:`case_file_problem`: its footer read, no row read),
        each with one line on stderr saying ``then``; their ids."""
        expected = schema(self.study)
        damaged = []
        for path in sorted(self.cases_dir.glob("case-*.parquet")):
            problem = case_file_problem(path, expected)
            if problem is not None:
                self.set_aside(path, problem, then)
                damaged.append(path.stem.removeprefix("case-"))
        return damaged

    def set_aside(self, path: Path, problem: str, then: str) -> Path:
        """Move the damaged case file ``path`` to ``damaged/<name>.<UTC time>`` (listed in run.json first),
        with one line on stderr and in log.txt."""
        from ..runs.folder import note_written

        folder = self.out / "damaged"
        folder.mkdir(exist_ok=True)
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        target, n = folder / f"{path.name}.{stamp}", 1
        while target.exists():
            n += 1
            target = folder / f"{path.name}.{stamp}-{n}"
        note_written(target)
        os.replace(path, target)
        line = f"{path} is damaged ({problem}); moved to {target}; {then}"
        print(f"warning: {line}", file=sys.stderr, flush=True)
        self.log(f"damaged {path.stem.removeprefix('case-')}: {line}")
        return target

    def forget_failed(self) -> set[str]:
        """Remove the failed cases from the dataset (they run again); their ids."""
        failed = set()
        for p in sorted(self.cases_dir.glob("case-*.parquet")):
            try:
                status = pq.read_table(p, columns=["status"]).column("status").to_pylist()
            except (pa.ArrowException, OSError) as exc:  # a footer intact over damaged pages
                self.set_aside(p, _first_line(exc), "its case runs again")
                continue
            if "failed" in status:
                failed.add(p.stem.removeprefix("case-"))
        for cid in sorted(failed):
            (self.cases_dir / f"case-{cid}.parquet").unlink()
            (self.timeseries_dir / f"case-{cid}.parquet").unlink(missing_ok=True)
        return failed

    def done(self) -> set[str]:
        return {p.stem.removeprefix("case-") for p in self.cases_dir.glob("case-*.parquet")}

    def write(self, case: dict, result: dict) -> None:
        """Append one finished case (its time series first, when kept)."""
        ts = result.get("timeseries")
        if ts:
            self.timeseries_dir.mkdir(exist_ok=True)
            _atomic_write(pa.table(ts), self.timeseries_dir / f"case-{case['case_id']}.parquet")
        _atomic_write(case_table(self.study, case, result), self.cases_dir / f"case-{case['case_id']}.parquet")

    def log(self, text: str) -> None:
        with open(self.out / "log.txt", "a") as fh:
            fh.write(text + "\n")

    def read(self, then: str = "left out of the summary; the next sweep of this study runs it again") -> pa.Table:
        """Every finished case (as :func:`read_dataset`); when that fails, case by case, each file that does
        not read whole with this study's columns moved aside (:meth:`set_aside`, saying ``then``)."""
        try:
            return read_dataset(self.out)
        except (pa.ArrowException, OSError):
            pass
        expected, tables = schema(self.study), []
        for path in sorted(self.cases_dir.glob("case-*.parquet")):
            problem = case_file_problem(path, expected)
            if problem is None:
                try:
                    table = pq.read_table(path)
                    problem = case_file_problem(path, expected, table)
                except (pa.ArrowException, OSError) as exc:
                    problem = _first_line(exc)
            if problem is None:
                tables.append(table)
            else:
                self.set_aside(path, problem, then)
        return pa.concat_tables(tables) if tables else expected.empty_table()


def _first_line(exc: BaseException) -> str:
    """``Type: message`` of ``exc``, its first line, without pyarrow's "Could not open ... '<path>': "."""
    import re

    text = (str(exc).strip().splitlines() or [""])[0]
    text = re.sub(r"^Could not open Parquet input source '[^']*': ", "", text)
    return f"{type(exc).__name__}: {text}".rstrip(": ")


def case_file_problem(path: Path, expected: pa.Schema, table: pa.Table | None = None) -> str | None:
    """What is wrong with the case file ``path`` (None: nothing): not a Parquet file pyarrow opens (cut,
    emptied), other columns than ``expected``, or no row. Only its footer is read, unless ``table``
    (the file, read whole) is given."""
    if table is None:
        try:
            with pq.ParquetFile(path) as f:
                found, rows = f.schema_arrow, f.metadata.num_rows
        except (pa.ArrowException, OSError) as exc:
            return _first_line(exc)
    else:
        found, rows = table.schema, table.num_rows
    if not found.equals(expected):
        types = {f.name: f.type for f in expected}
        parts = [f"no column {n}" for n in expected.names if n not in found.names]
        parts += [f"a column {f.name} of no case" for f in found if f.name not in types]
        parts += [
            f"{f.name} of type {f.type}, not {types[f.name]}" for f in found if types.get(f.name, f.type) != f.type
        ]
        return "not this study's columns: " + ("; ".join(parts[:3]) or "in another order")
    if rows < 1:
        return "it holds no row (a case file holds one row per iteration, at least one)"
    return None


def read_dataset(out: str | Path) -> pa.Table:
    """Every finished case of the study in ``out`` (one row per kept iteration)."""
    import pyarrow.dataset as ds

    return ds.dataset(Path(out) / "cases", format="parquet").to_table()
