"""A study's results as one Parquet dataset: ``<out>/cases/case-<id>.parquet``, one file per case.

Each file is written under a temporary name starting with "." (which pyarrow.dataset skips)
and renamed into place, so a reader, a kill or a resume never sees half a case. One row per
kept iteration (a case with none has one row with a null ``iteration``); the case's
factors, seeds, error, convergence and analysis columns repeat on each row.
"""

from __future__ import annotations

import json
import os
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
        from ..errors import ConfigError

        self.cases_dir.mkdir(parents=True, exist_ok=True)
        meta = self.out / "study.json"
        info = {
            "name": self.study.name,
            "study_file": str(self.study.file),
            "fingerprint": self.study.fingerprint,
            "cases": len(self.study.cases),
        }
        if meta.is_file():
            old = json.loads(meta.read_text())
            if old.get("fingerprint") != self.study.fingerprint:
                raise ConfigError(
                    str(self.study.file),
                    "--out",
                    str(self.out),
                    f"holds the results of another study or another version of this one "
                    f"({old.get('name')}, fingerprint {old.get('fingerprint')}, this one "
                    f"{self.study.fingerprint}); give a new --out",
                )
        else:
            tmp = meta.with_name(".study.json.tmp")
            tmp.write_text(json.dumps(info, indent=2))
            os.replace(tmp, meta)
        for folder in (self.cases_dir, self.timeseries_dir):  # writes a kill interrupted; their cases run again
            for stale in folder.glob(".*.tmp") if folder.is_dir() else ():
                stale.unlink()
        return self.done()

    def forget_failed(self) -> set[str]:
        """Remove the failed cases from the dataset (they run again); their ids."""
        failed = {
            p.stem.removeprefix("case-")
            for p in self.cases_dir.glob("case-*.parquet")
            if "failed" in pq.read_table(p, columns=["status"]).column("status").to_pylist()
        }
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

    def read(self) -> pa.Table:
        return read_dataset(self.out)


def read_dataset(out: str | Path) -> pa.Table:
    """Every finished case of the study in ``out`` (one row per kept iteration)."""
    import pyarrow.dataset as ds

    return ds.dataset(Path(out) / "cases", format="parquet").to_table()
