"""A run's results, from its record or its folder: metrics.json, figures, comparison.md, Table II.

``write_results`` (a scenario's methods) and ``experiment.write_system_results`` (a system file's
run) write them from MethodRuns; ``rebuild`` reads the MethodRuns back from a run folder and calls
the same two, at the end of a run and for ``wpl-mbd report``, so a report of a finished run gives
the same files. For an unfinished one (``run.json`` still ``running``: killed, or crashed) they
cover the samples and iterations up to the last flush and are marked as such.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..assembly.run import MethodRun
from ..config.scenario import Scenario
from ..errors import OutputError
from ..learning import METHOD_NAMES
from ..runs import atomic
from ..runs.folder import MANIFEST
from ..runs.manifest import Manifest
from ..runs.recording import load_method_run
from ..runs.stream import recover_unflushed
from . import comparison, figures, outputs
from .experiment import write_system_results
from .metrics import method_metrics


def write_results(
    scenario: Scenario, runs: dict[str, MethodRun], out: Path, timeseries: bool = True, status: str | None = None
) -> dict[str, dict]:
    """metrics.json, figures, comparison.md (and the time series unless already streamed there), written
    even when a method failed half-way; ``status`` (run.json's) marks an unfinished run."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    metrics = {name: method_metrics(scenario, run) for name, run in runs.items()}
    outputs.write_metrics(out / "metrics.json", scenario.scenario.name, metrics, status)
    if timeseries:
        for run in runs.values():
            outputs.write_timeseries(out, run)
    path = scenario.path.geometry()
    outputs.figure(figures.fig4_paths, out / "fig4-paths.png", runs, path)
    paper_three = [m for m in ("adam", "ilc", "proposed") if m in runs]
    if paper_three:
        outputs.figure(
            lambda o: figures.fig5a_force_function(metrics, o, paper_three), out / "fig5a-force-function.png"
        )
        if all(len(runs[m].records) >= 3 for m in paper_three):  # Fig. 5b needs a third iteration
            outputs.figure(
                lambda o: figures.fig5b_force_iteration3(runs, o, paper_three), out / "fig5b-force-iteration3.png"
            )
    if all(m in runs for m in METHOD_NAMES):
        c = scenario.convergence
        text = comparison.comparison_markdown(
            scenario.scenario.name, metrics, c.criterion, c.path_error_tolerance_m, scenario.scenario.iterations
        )
        atomic.write_text(out / "comparison.md", outputs.unfinished_banner(status) + text)
    return metrics


def load_runs(folder: str | Path, manifest: Manifest | None = None) -> dict[str, MethodRun]:
    """The MethodRun of every method recorded in ``folder`` (kind ``signals``: one, named "none")."""
    manifest = manifest or Manifest.load(folder)
    signals = manifest.data["kind"] == "signals"
    return {
        name: load_method_run(folder, None if signals else name, entry)
        for name, entry in manifest.data["methods"].items()
        if "timeseries" in entry
    }


def _scenario(folder: Path, config) -> Scenario:
    """The scenario a run.json's ``config`` holds (OutputError, one line, when it holds none)."""
    from pydantic import ValidationError

    try:
        return Scenario.model_validate_json(json.dumps(config["scenario"]))
    except ValidationError as exc:
        error = exc.errors()[0]
        why = f"{'.'.join(map(str, error['loc']))}: {error['msg']}"
    except (KeyError, TypeError, ValueError):
        why = 'no "config" ... "scenario" object'
    raise OutputError(f'{folder / MANIFEST}: its "config" holds no valid scenario ({why}); nothing to rebuild from')


def rebuild(folder: str | Path, status: str | None = None) -> dict[str, dict]:
    """Write metrics.json, figures and tables of ``folder`` from its files; the metrics per method.

    ``status`` is the run's (default: run.json's); ``running`` marks the outputs unfinished."""
    folder = Path(folder)
    manifest = Manifest.load(folder)  # a wpl-mbd run's, listing no path outside the folder
    status = status or manifest.status
    for entry in manifest.data["methods"].values():  # rows a dead writer had handed to the OS only
        if "timeseries" in entry:
            try:
                recover_unflushed(folder / entry["timeseries"])
            except OutputError:  # e.g. the disk is still full: the rows stay where the reader finds them
                pass
    runs = load_runs(folder, manifest)
    if not runs:  # ended (killed) before its first method recorded a row: nothing to rebuild
        return {}
    for name, run in runs.items():
        if status == "running" and not manifest.data["methods"][name].get("done") and run.error is None:
            run.error = "unfinished: the process ended during this method (killed or crashed)"
    kind, config = manifest.data["kind"], manifest.data.get("config")
    if kind == "scenario":
        return write_results(_scenario(folder, config), runs, folder, timeseries=False, status=status)
    if kind == "system":
        scenario = _scenario(folder, config)
        try:
            system = config["system"]["system"]["name"]  # type: ignore[index]
        except (KeyError, TypeError):
            system = None
        if not isinstance(system, str) or len(runs) != 1:
            raise OutputError(
                f'{folder / MANIFEST}: not a system run\'s record (it has one method and "config" ... "system" ... '
                '"name")'
            )
        ((method, run),) = runs.items()
        metrics = method_metrics(scenario, run)
        write_system_results(system, run, metrics, scenario.path.geometry(), folder, status, timeseries=False)
        return {method: metrics}
    return {}  # signals: the time series is the result


def write_text_signals(run: MethodRun, out: Path) -> None:
    """String outputs (FMI String ports) beside the numeric time series: ``timeseries-text.csv``."""
    text = run.text_recorder
    if text is None or not len(text):
        return
    with atomic.replacing(Path(out) / "timeseries-text.csv") as tmp:
        text.write_csv(tmp)
