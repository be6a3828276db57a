"""Run methods on a scenario and write metrics.json, time series, figures and comparison.md."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from .assembly import MethodRun, run_method
from .config.scenario import Scenario
from .evaluation.metrics import iteration_metrics, iterations_to_converge
from .learning import METHOD_NAMES
from .report import comparison, figures, outputs
from .runs import atomic


def method_metrics(scenario: Scenario, run: MethodRun) -> dict:
    rows = iteration_metrics(run, scenario.path.geometry())
    c = scenario.convergence
    alt = "mean_path_error" if c.criterion == "force_function_zero" else "force_function_zero"
    return {
        "iterations": rows,
        "iterations_to_converge": iterations_to_converge(rows, c.criterion, c.path_error_tolerance_m),
        "convergence_criterion": c.criterion,
        "iterations_to_converge_alternative": iterations_to_converge(rows, alt, c.path_error_tolerance_m),
        "alternative_criterion": alt,
        "steps": run.steps,
        "error": run.error,
    }


def run_methods(
    scenario: Scenario, methods: tuple[str, ...], progress: bool = True, session=None
) -> dict[str, MethodRun]:
    """Run each method in turn; with ``session`` (``wpl_mbd.runs.RunSession``) each method streams its
    record into the run folder as it goes, and after an interrupt the remaining methods are not started."""
    total = len(methods) * scenario.scenario.iterations
    runs: dict[str, MethodRun] = {}
    with tqdm(total=total, unit="iteration", disable=not progress, desc=scenario.scenario.name) as bar:
        for name in methods:
            bar.set_postfix_str(name)
            done = [0]

            def tick(n: int, done: list[int] = done) -> None:
                if n > done[0]:
                    bar.update(n - done[0])
                    done[0] = n

            recording = session.recording(name) if session is not None else None
            runs[name] = run = run_method(scenario, name, progress=tick, recording=recording)
            if session is not None:
                session.method_done(run)
            bar.update(scenario.scenario.iterations - done[0])
            if run.error and run.error.startswith("interrupted"):
                break
    return runs


def write_results(
    scenario: Scenario, runs: dict[str, MethodRun], out: Path, timeseries: bool = True, status: str | None = None
) -> dict:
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
