"""Writing a run's results: metrics.json, time-series CSVs, figures; every file replaced atomically."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..runs import atomic


def json_safe(value):
    """``value`` with non-finite floats as None and numpy scalars and arrays as Python ones (JSON-ready)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def run_note(status: str | None) -> dict | None:
    """The ``run`` entry of metrics.json: the run's status and whether its record is complete."""
    if status is None:
        return None
    note = {"status": status, "unfinished": status == "running"}
    if status == "running":
        note["note"] = (
            "the run did not finish (its process ended while running: killed or crashed); "
            "these metrics cover the samples and iterations recorded up to its last flush"
        )
    return note


def write_metrics(path: Path, scenario: str, methods: dict[str, dict], status: str | None = None) -> Path:
    """``{"scenario": ..., "run": {...}, "methods": {NAME: {"iterations": [...], "iterations_to_converge": K, ...}}}``."""
    data: dict[str, object] = {"scenario": scenario}
    if status is not None:
        data["run"] = run_note(status)
    data["methods"] = methods
    return atomic.write_json(path, json_safe(data))


def write_timeseries(out_dir: Path, run) -> Path:
    """``timeseries-<method>.csv``: already there when the run streamed into this folder."""
    path = Path(out_dir) / f"timeseries-{run.method}.csv"
    sink = run.recorder.sink
    if sink is not None and Path(sink.path).resolve() == path.resolve():
        return path
    with atomic.replacing(path, suffix=".csv") as tmp:
        run.recorder.write_csv(tmp)
    return path


def figure(draw, path: Path, *args) -> Path:
    """``draw(*args, out)`` (a ``report.figures`` function) into ``path``, atomically."""
    with atomic.replacing(path, suffix=Path(path).suffix) as tmp:
        draw(*args, tmp)
    return Path(path)


def unfinished_banner(status: str | None) -> str:
    """A first line for tables of a run that did not finish ("" otherwise)."""
    if status != "running":
        return ""
    return (
        "> **Unfinished run**: its process ended while running (killed or crashed); the figures below cover "
        "what was recorded up to its last flush.\n\n"
    )
