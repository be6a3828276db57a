"""Metrics, tables and figures of a run folder, rebuilt from what it recorded (``wpl-mbd report``).

The same code writes them at the end of a run, so a report of a finished run gives the same
files; for an unfinished one (``run.json`` still ``running``: killed, or crashed) they cover the
samples and iterations up to the last flush and are marked as such.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import OutputError
from .manifest import Manifest
from .recording import load_method_run


def load_runs(folder: str | Path, manifest: Manifest | None = None) -> dict:
    """The MethodRun of every method recorded in ``folder`` (kind ``signals``: one, named "none")."""
    manifest = manifest or Manifest.read(folder)
    signals = manifest.data["kind"] == "signals"
    return {
        name: load_method_run(folder, None if signals else name, entry)
        for name, entry in manifest.data["methods"].items()
        if "timeseries" in entry
    }


def _scenario(config: dict):
    from ..config.scenario import Scenario

    return Scenario.model_validate_json(json.dumps(config["scenario"]))


def rebuild(folder: str | Path, status: str | None = None) -> dict[str, dict]:
    """Write metrics.json, figures and tables of ``folder`` from its files; the metrics per method.

    ``status`` is the run's (default: run.json's); ``running`` marks the outputs unfinished."""
    from ..report.experiment import write_system_results
    from ..reproduce import method_metrics, write_results
    from .stream import recover_unflushed

    folder = Path(folder)
    manifest = Manifest.read(folder)
    status = status or manifest.status
    for entry in manifest.data["methods"].values():  # rows a dead writer had handed to the OS only
        if "timeseries" in entry:
            try:
                recover_unflushed(folder / entry["timeseries"])
            except OutputError:  # e.g. the disk is still full: the rows stay where the reader finds them
                pass
    runs = load_runs(folder, manifest)
    for name, run in runs.items():
        if status == "running" and not manifest.data["methods"][name].get("done") and run.error is None:
            run.error = "unfinished: the process ended during this method (killed or crashed)"
    kind, config = manifest.data["kind"], manifest.data["config"]
    if kind == "scenario":
        return write_results(_scenario(config), runs, folder, timeseries=False, status=status)
    if kind == "system":
        scenario = _scenario(config)
        ((method, run),) = runs.items()
        metrics = method_metrics(scenario, run)
        write_system_results(
            config["system"]["system"]["name"], run, metrics, scenario.path.geometry(), folder, status, timeseries=False
        )
        return {method: metrics}
    return {}  # signals: the time series is the result
