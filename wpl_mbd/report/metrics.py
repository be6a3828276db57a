"""A method's entry in metrics.json: its per-iteration metrics and iterations to converge under both criteria."""

from __future__ import annotations

from ..assembly.run import MethodRun
from ..config.scenario import Scenario
from ..evaluation.metrics import iteration_metrics, iterations_to_converge


def method_metrics(scenario: Scenario, run: MethodRun) -> dict:
    """``{"iterations": [...], "iterations_to_converge": K, ...}`` of ``run`` (keys: docs/outputs.md)."""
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
