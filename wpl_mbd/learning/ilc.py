"""Waypoint ILC law (Eq. 12)."""

from __future__ import annotations

import numpy as np

from ..errors import LearningError


def ilc_update(waypoints_star: np.ndarray, forces: np.ndarray, learning_rate: float) -> np.ndarray:
    """Eq. 12: W_{t+1} = W_t* + lambda F_{h_t}; waypoints (N, d) in m, forces (N, d) in N."""
    waypoints_star = np.asarray(waypoints_star, dtype=float)
    forces = np.asarray(forces, dtype=float)
    if waypoints_star.shape != forces.shape:
        raise LearningError(
            f"ILC update needs one force per waypoint: waypoints {waypoints_star.shape}, forces {forces.shape}"
        )
    if not learning_rate > 0:
        raise LearningError(f"ILC learning rate = {learning_rate!r}: must be > 0")
    return waypoints_star + learning_rate * forces
