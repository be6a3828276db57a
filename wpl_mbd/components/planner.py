"""Constant-speed point-to-point path planner (the paper's simulation: "we set a constant speed")."""

from __future__ import annotations

import numpy as np


class ConstantSpeedPlanner:
    """Moves a reference in a straight line to the segment end, one step of ``h`` at a time.

    A segment of length L takes m = max(1, round(L / (speed h))) equal steps (the speed is the
    set speed up to that rounding: exactly it on long segments); every k-th step, with
    k = max(1, round(spacing / (L / m))), and the last one end on a path point p_n, where the
    force is evaluated. So path points are about ``spacing`` apart and the reference is exactly
    on them when they are reached.
    """

    def __init__(self, speed_m_per_s: float, spacing_m: float, step_s: float, position: np.ndarray) -> None:
        self.speed, self.spacing, self.h = float(speed_m_per_s), float(spacing_m), float(step_s)
        self.position = np.array(position, dtype=float)
        self.velocity = np.zeros_like(self.position)
        self._start, self._delta = self.position.copy(), np.zeros_like(self.position)
        self._steps = self._done = 0
        self._every = 1

    def plan(self, end: np.ndarray, start: np.ndarray | None = None, speed_m_per_s: float | None = None) -> None:
        """New segment from ``start`` (default: the current reference) to ``end``."""
        if start is not None:
            self.position = np.array(start, dtype=float)
        if speed_m_per_s is not None:
            self.speed = float(speed_m_per_s)
        self._start = self.position.copy()
        self._delta = np.asarray(end, dtype=float) - self._start
        length = float(np.sqrt(self._delta @ self._delta))
        self._steps = max(1, round(length / (self.speed * self.h)))
        step_length = length / self._steps
        self._every = max(1, round(self.spacing / step_length)) if step_length > 0 else 1
        self._done = 0

    @property
    def end(self) -> np.ndarray:
        """The current segment's end point."""
        return self._start + self._delta

    @property
    def segment_done(self) -> bool:
        return self._done >= self._steps

    def advance(self) -> bool:
        """Move for one step; True if the reference is now on a path point."""
        if self.segment_done:
            self.velocity[:] = 0.0
            return False
        self._done += 1
        new = self._start + (self._done / self._steps) * self._delta
        self.velocity = (new - self.position) / self.h
        self.position = new
        return self._done % self._every == 0 or self._done == self._steps


class HandProgressPlanner:
    """Moves a reference along a straight segment as far as the measured hand has progressed.

    Progress is measured along the task direction e (unit vector, P_0 -> P_N of the iteration):
    sigma(p) = p . e. On a segment S -> E the reference is S + f (E - S) with
    f = (sigma_ref - sigma(S)) / (sigma(E) - sigma(S)), where sigma_ref follows the hand's sigma,
    never backwards and never past sigma(E); the segment is done when sigma_ref is within
    ``tolerance_m`` of sigma(E). Path points: the segment's sigma extent is cut into
    m = max(1, round(extent / spacing)) equal parts, a path point at the end of each (the last
    one at E). A segment with no extent (sigma(E) <= sigma(S): the hand is already past E) is done
    at the next step, with a path point where the reference is, which does not move.
    """

    def __init__(
        self, spacing_m: float, step_s: float, position: np.ndarray, direction: np.ndarray, tolerance_m: float = 1e-4
    ) -> None:
        direction = np.asarray(direction, dtype=float)
        norm = float(np.sqrt(direction @ direction))
        if not norm > 0:
            raise ValueError(f"direction {direction.tolist()} must not be zero")
        self.direction = direction / norm
        self.spacing, self.h, self.tolerance = float(spacing_m), float(step_s), float(tolerance_m)
        self.position = np.array(position, dtype=float)
        self.velocity = np.zeros_like(self.position)
        self._start, self._delta = self.position.copy(), np.zeros_like(self.position)
        self._s0 = self._s1 = self._s = float(self.position @ self.direction)
        self._parts, self._part = 1, 0
        self._done = True

    def progress(self, point: np.ndarray) -> float:
        """sigma(point): the progress coordinate along the task direction (m)."""
        return float(np.asarray(point, dtype=float) @ self.direction)

    def plan(self, end: np.ndarray, start: np.ndarray | None = None) -> None:
        """New segment from ``start`` (default: the current reference) to ``end``."""
        if start is not None:
            self.position = np.array(start, dtype=float)
        self._start = self.position.copy()
        self._delta = np.asarray(end, dtype=float) - self._start
        self._s0 = self._s = self.progress(self._start)
        self._s1 = self.progress(end)
        extent = self._s1 - self._s0
        self._parts = max(1, round(extent / self.spacing)) if extent > 0 else 1
        self._part = 0
        self._done = False

    @property
    def segment_done(self) -> bool:
        return self._done

    def advance(self, measured: np.ndarray) -> bool:
        """Move for one step to the measured hand's progress; True if the reference is now on a path point."""
        if self._done:
            self.velocity[:] = 0.0
            return False
        extent = self._s1 - self._s0
        if extent <= 0:  # the hand is past the segment's end already
            self.velocity[:] = 0.0
            self._done = True
            return True
        s = min(max(self.progress(measured), self._s), self._s1)
        if self._s1 - s <= self.tolerance:
            s = self._s1
        f = (s - self._s0) / extent
        new = self._start + self._delta if s == self._s1 else self._start + f * self._delta
        self.velocity = (new - self.position) / self.h
        self.position, self._s = new, s
        if s == self._s1:
            self._done = True
            return True
        part = int(np.floor(f * self._parts + 1e-9))
        if part > self._part:
            self._part = part
            return True
        return False
