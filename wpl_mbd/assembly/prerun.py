"""Before a run: the loud warning of an ILC the analysis shows does not converge, the size estimate
of its record (for the run folder's free-space check) and the configuration ``run.json`` records."""

from __future__ import annotations

import sys

from ..config.scenario import Scenario
from ..learning.ilc import ilc_contraction
from .from_system_file import BuiltSystem


def warn_if_divergent(scenario: Scenario, method: str, stiffness_N_per_m: float | None = None) -> bool:
    """Print a loud warning before a run whose ILC the analysis shows does not converge."""
    if method not in ("proposed", "ilc"):
        return False
    lam = scenario.ilc.learning_rate_m_per_N if method == "proposed" else scenario.spatial_ilc.learning_rate_m_per_N
    k = stiffness_N_per_m or scenario.human.stiffness_N_per_m
    rho = ilc_contraction(lam, k)
    if rho >= 1.0:
        bar = "!" * 78
        print(
            f"{bar}\nWARNING ({method}): ILC DOES NOT CONVERGE: rho(I - lambda K_h) = {rho:.6g} >= 1 "
            f"(lambda K_h = {lam * k:.6g}; admissible 0 < lambda < {2 / k:.6g} m/N for K_h = {k:.6g} N/m); "
            f"the waypoint error grows every iteration (wpl-mbd analyze gives the full analysis)\n{bar}",
            file=sys.stderr,
        )
    return rho >= 1.0


def record_bytes(rows: int, columns: int) -> int:
    """An upper estimate of a time series' size: rows x columns x 20 bytes, plus 1 MB for figures."""
    return rows * columns * 20 + 1_000_000


def system_config(built: BuiltSystem) -> dict:
    """What ``run.json`` records of a built system: the system file, its scenario, method and iterations."""
    return {
        "system": built.spec.model_dump(mode="json", by_alias=True),
        "scenario": built.scenario.model_dump(mode="json") if built.scenario is not None else None,
        "method": built.method if built.controller is not None else None,
        "iterations": built.iterations,
    }
