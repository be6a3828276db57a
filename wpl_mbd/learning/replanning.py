"""Algorithm 1's traversal of W_t with the recursive ``Updatewaypoints``, run online.

The recursion of Algorithm 1 (lines 14-33) is executed as the robot moves, one path point at
a time: at path point p_n with ||F_h|| > f_tau, Adam moves the current end point to
P* = P_end + step (Eq. 11); if |p_n P*| > R the segment is re-planned from p_n to P*
(the recursive call, line 26), else P* is final (line 29). A segment ends when the robot
reaches its end point; that final P* replaces P_{i+1} in W_t* and the robot heads to
P_{i+2} (Section III-A). The force function eps_t (Eq. 6) is accumulated at every path point.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..errors import LearningError
from .adam import AdamWaypointOptimiser


class DecisionKind(Enum):
    CONTINUE = "continue"  # keep moving along the current segment
    RETARGET = "retarget"  # re-plan from the current path point to ``target`` (line 26)
    NEXT = "next"  # this waypoint is final; plan from the current point to ``target``
    DONE = "done"  # P_N reached: the iteration is over


@dataclass(frozen=True)
class Decision:
    kind: DecisionKind
    target: np.ndarray | None = None


FORCE_SAMPLES = ("arrival", "trigger")


class WaypointWalker:
    """One iteration's traversal of the waypoints W_t (N, d), optionally with Adam re-planning."""

    def __init__(
        self,
        waypoints: np.ndarray,
        adam: AdamWaypointOptimiser | None,
        threshold_N: float,
        replan_radius_m: float,
        max_replans_per_segment: int,
    ) -> None:
        waypoints = np.array(waypoints, dtype=float)
        if waypoints.ndim != 2 or waypoints.shape[0] < 2:
            raise LearningError(f"waypoints must have shape (N >= 2, d), got {waypoints.shape}")
        if not replan_radius_m > 0:
            raise LearningError(f"replan radius R = {replan_radius_m!r}: must be > 0")
        self.waypoints = waypoints
        self.waypoints_star = waypoints.copy()  # W_t*, filled as waypoints become final
        self.arrival_forces = np.zeros_like(waypoints)  # F_h sampled at each final waypoint
        self.trigger_forces = np.full_like(waypoints, np.nan)  # F_h* of the last Adam update (Fig. 2)
        self.adam = adam
        self.threshold_N = threshold_N
        self.replan_radius_m = replan_radius_m
        self.max_replans = max_replans_per_segment
        self.index = 0  # index of the waypoint the robot is heading to
        self.target = waypoints[0].copy()
        self.replans = 0
        self.force_function_N = 0.0  # eps_t, Eq. 6
        self.waypoints_added = 0  # new waypoints P* generated (Adam updates)
        self.path_points = 0

    @property
    def waypoints_moved(self) -> int:
        return int(np.count_nonzero(~np.isnan(self.trigger_forces[:, 0])))

    def start(self, force: np.ndarray) -> Decision:
        """The robot is at P_0: record its force and head to P_1."""
        self.arrival_forces[0] = force
        self.index, self.target = 1, self.waypoints[1].copy()
        return Decision(DecisionKind.NEXT, self.target.copy())

    def observe(self, position: np.ndarray, force: np.ndarray, reached: bool) -> Decision:
        """The robot is at path point p_n with force F_h; ``reached`` if p_n is the segment end."""
        self.path_points += 1
        force = np.asarray(force, dtype=float)
        norm = float(np.linalg.norm(force))
        if norm >= self.threshold_N:  # Eq. 6
            self.force_function_N += norm
        if self.adam is not None and norm > self.threshold_N and self.replans < self.max_replans:
            self.target = self.target + self.adam.step(force)  # Eq. 11: P* = P_end + ...
            self.trigger_forces[self.index] = force
            self.waypoints_added += 1
            self.replans += 1
            if np.linalg.norm(self.target - np.asarray(position)) > self.replan_radius_m:
                return Decision(DecisionKind.RETARGET, self.target.copy())
            return self._finish_waypoint(force)  # |p_n P*| <= R: P_end = P* (line 29)
        if reached:
            return self._finish_waypoint(force)
        return Decision(DecisionKind.CONTINUE)

    def finish(self, force: np.ndarray) -> Decision:
        """Make the current end point final where it is (the robot will not re-plan to it): P_end = P*,
        F_h of this path point as its force; head to the next waypoint (or DONE)."""
        return self._finish_waypoint(np.asarray(force, dtype=float))

    def _finish_waypoint(self, force: np.ndarray) -> Decision:
        i = self.index
        self.waypoints_star[i] = self.target
        self.arrival_forces[i] = force
        self.index, self.replans = i + 1, 0
        if self.index == len(self.waypoints):
            return Decision(DecisionKind.DONE)
        self.target = self.waypoints[self.index].copy()
        return Decision(DecisionKind.NEXT, self.target.copy())

    def forces(self, sample: str) -> np.ndarray:
        """F_{h_t} per waypoint: at arrival, or the trigger force F* where Adam moved it."""
        if sample == "arrival":
            return self.arrival_forces.copy()
        if sample == "trigger":
            moved = ~np.isnan(self.trigger_forces[:, 0])
            out = self.arrival_forces.copy()
            out[moved] = self.trigger_forces[moved]
            return out
        raise LearningError(f"force sample = {sample!r}: must be one of {FORCE_SAMPLES}")
