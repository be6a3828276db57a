"""Constant-speed point-to-point path planner (the paper's simulation: "we set a constant speed")."""

from __future__ import annotations

import math

import numpy as np


class ConstantSpeedPlanner:
    """Moves a reference in a straight line to the segment end, through path points p_n.

    A segment of length L gets n = max(1, round(L / spacing)) evenly spaced path points, the
    last one being the end (so path points are about ``spacing`` apart on every segment). The reference moves at ``speed`` and stops exactly on each path point, so
    the force is always evaluated on a path point.
    """

    def __init__(self, speed_m_per_s: float, spacing_m: float, position: np.ndarray) -> None:
        self.speed, self.spacing = float(speed_m_per_s), float(spacing_m)
        self.position = np.array(position, dtype=float)
        self.velocity = np.zeros_like(self.position)
        self._points = np.empty((0, self.position.size))
        self._next = 0

    def plan(self, end: np.ndarray, start: np.ndarray | None = None, speed_m_per_s: float | None = None) -> None:
        """New segment from ``start`` (default: the current reference) to ``end``."""
        if start is not None:
            self.position = np.array(start, dtype=float)
        if speed_m_per_s is not None:
            self.speed = float(speed_m_per_s)
        end = np.asarray(end, dtype=float)
        n = max(1, round(float(np.linalg.norm(end - self.position)) / self.spacing))
        k = np.arange(1, n + 1)[:, None] / n
        self._points = self.position + k * (end - self.position)
        self._next = 0

    @property
    def segment_done(self) -> bool:
        return self._next >= len(self._points)

    def advance(self, h: float) -> bool:
        """Move for ``h`` seconds; True if the reference stopped on a path point."""
        if self.segment_done:
            self.velocity[:] = 0.0
            return False
        target = self._points[self._next]
        delta = target - self.position
        dist, budget = math.sqrt(float(delta @ delta)), self.speed * h
        if dist <= budget * (1.0 + 1e-9):  # rounding: a path point exactly one step away is reached
            self.velocity = delta / h
            self.position = target.copy()
            self._next += 1
            return True
        step = delta * (budget / dist)
        self.velocity = step / h
        self.position = self.position + step
        return False
