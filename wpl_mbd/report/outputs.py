"""Writing a run's results: metrics.json, one time-series CSV per method."""

from __future__ import annotations

import json
import math
from pathlib import Path


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def write_metrics(path: Path, scenario: str, methods: dict[str, dict]) -> Path:
    """``{"scenario": ..., "methods": {NAME: {"iterations": [...], "iterations_to_converge": K, ...}}}``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean({"scenario": scenario, "methods": methods}), indent=2) + "\n")
    return path


def write_timeseries(out_dir: Path, run) -> Path:
    return run.recorder.write_csv(Path(out_dir) / f"timeseries-{run.method}.csv")
