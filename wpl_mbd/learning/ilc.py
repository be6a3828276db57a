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


def ilc_contraction(learning_rate, stiffness) -> float:
    """Spectral radius of I - lambda K_h, the ILC error map of Eq. 15 (converges iff < 1).

    Scalars, per-axis vectors or matrices; the full analysis is in ``wpl_mbd.analysis``."""
    lam = np.atleast_2d(np.diag(learning_rate) if np.ndim(learning_rate) == 1 else learning_rate)
    k = np.atleast_2d(np.diag(stiffness) if np.ndim(stiffness) == 1 else stiffness)
    n = max(lam.shape[0], k.shape[0])
    lam = lam * np.eye(n) if lam.shape == (1, 1) else lam
    k = k * np.eye(n) if k.shape == (1, 1) else k
    return float(np.max(np.abs(np.linalg.eigvals(np.eye(n) - lam @ k))))
