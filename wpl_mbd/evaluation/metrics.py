"""Per-iteration metrics from a recorded run, and ``iterations_to_converge``.

Samples of iteration t are those recorded while the controller reported ``iteration = t`` and
``learning = 1`` (P_0 to P_N; the return is excluded). Path error: the distance from the hand
position to the desired path curve (its nearest point).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..geometry import SinusoidPath


def path_errors(positions: np.ndarray, path: SinusoidPath) -> np.ndarray:
    """Distance (m) of each position (n, 3) to the desired path curve."""
    return path.distances(positions)


def iteration_metrics(run, path: SinusoidPath) -> list[dict]:
    """One dict per finished iteration, with the keys of metrics.json."""
    rec = run.recorder
    it, learning = rec["controller.iteration"], rec["controller.learning"]
    force = np.column_stack([rec[c] for c in run.force_columns])
    pos = np.column_stack([rec[c] for c in run.position_columns])
    in_iteration = learning == 1.0
    errors = np.full(len(pos), np.nan)
    errors[in_iteration] = path_errors(pos[in_iteration], path)
    rows = []
    for record in run.records:
        s = record.summary
        mask = (it == s.iteration) & (learning == 1.0)
        fnorm = np.linalg.norm(force[mask], axis=1)
        err = errors[mask]
        rows.append(
            {
                "iteration": s.iteration,
                "force_function": float(s.force_function_N),
                "max_force_N": float(fnorm.max()),
                "mean_force_N": float(fnorm.mean()),
                "mean_path_error_m": float(err.mean()),
                "max_path_error_m": float(err.max()),
                "period_s": float(record.period_s),
                "waypoints_added": int(s.waypoints_added),
                "waypoints_moved": int(s.waypoints_moved),
                "samples": int(mask.sum()),
            }
        )
    return rows


def iterations_to_converge(rows: list[dict], criterion: str, path_error_tolerance_m: float) -> int | None:
    """First iteration from which the criterion holds for every later recorded iteration, else None.

    ``force_function_zero``: eps_t = 0 (Eq. 6; Algorithm 1 line 2 stops when eps_t = 0).
    ``mean_path_error``: mean path error <= path_error_tolerance_m.
    """
    if criterion == "force_function_zero":
        ok = [r["force_function"] == 0.0 for r in rows]
    elif criterion == "mean_path_error":
        ok = [r["mean_path_error_m"] <= path_error_tolerance_m for r in rows]
    else:
        raise ConfigError(
            "<convergence>", "convergence.criterion", criterion, "must be 'force_function_zero' or 'mean_path_error'"
        )
    first = None
    for row, good in zip(rows, ok):
        if good and first is None:
            first = row["iteration"]
        elif not good:
            first = None
    return first
