"""The four methods behind one interface: proposed (Algorithm 1), Adam-only [17],
spatial ILC [14], and no learning (impedance only, Fig. 7b)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import LearningError
from .adam import AdamParams, AdamWaypointOptimiser
from .ilc import ilc_update
from .replanning import FORCE_SAMPLES, Decision, WaypointWalker

METHOD_NAMES = ("proposed", "adam", "ilc", "none")
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class LearningParams:
    """Parameters shared by the methods (Table I and Section III)."""

    threshold_N: float = 1.0  # f_tau
    replan_radius_m: float = 0.002  # R
    max_replans_per_segment: int = 100  # safety bound on the recursion depth (not in the paper)
    adam: AdamParams = field(default_factory=AdamParams)
    ilc_learning_rate_m_per_N: float = 0.015  # lambda, Eq. 12
    ilc_force_sample: str = "arrival"
    spatial_ilc_learning_rate_m_per_N: float = 0.015
    spatial_ilc_spacing_m: float = 0.002
    axes: tuple[str, ...] = ("x", "y", "z")  # axes the learner sees forces on and moves waypoints along

    def __post_init__(self) -> None:
        if not self.axes or any(a not in AXES for a in self.axes) or len(set(self.axes)) != len(self.axes):
            raise LearningError(f"axes = {self.axes!r}: must be distinct axes out of {AXES}")
        if not self.threshold_N >= 0:
            raise LearningError(f"threshold_N = {self.threshold_N!r}: must be >= 0")
        if self.ilc_force_sample not in FORCE_SAMPLES:
            raise LearningError(f"ilc_force_sample = {self.ilc_force_sample!r}: must be one of {FORCE_SAMPLES}")
        if self.max_replans_per_segment < 1:
            raise LearningError(f"max_replans_per_segment = {self.max_replans_per_segment!r}: must be >= 1")


@dataclass(frozen=True)
class IterationSummary:
    """What one iteration did to the waypoints."""

    iteration: int
    waypoints: np.ndarray  # W_t, the reference of this iteration
    waypoints_star: np.ndarray  # W_t*, after the online (Adam) updates
    forces: np.ndarray  # F_{h_t} per waypoint, as used by Eq. 12
    force_function_N: float  # eps_t, Eq. 6
    waypoints_added: int  # new waypoints P* generated during the iteration
    waypoints_moved: int  # waypoints of W_t replaced by a P*
    next_waypoints: np.ndarray  # W_{t+1}


class WaypointMethod:
    """A waypoint learner driven path point by path point; subclasses set the two rules."""

    name = ""
    uses_adam = False

    def __init__(self, initial_waypoints: np.ndarray, params: LearningParams) -> None:
        self.params = params
        self.waypoints = self._initial(np.array(initial_waypoints, dtype=float))
        self.adam = AdamWaypointOptimiser(params.adam, self.waypoints.shape[1]) if self.uses_adam else None
        self.iteration = 0
        self.walker: WaypointWalker | None = None
        self._mask = np.array([1.0 if a in params.axes else 0.0 for a in AXES[: self.waypoints.shape[1]]])

    def _initial(self, waypoints: np.ndarray) -> np.ndarray:
        return waypoints

    def begin_iteration(self) -> np.ndarray:
        """Start iteration t += 1 (eps_t = 0, Algorithm 1 lines 3-4); returns W_t."""
        self.iteration += 1
        if self.adam is not None:
            self.adam.begin_iteration(self.iteration)
        p = self.params
        self.walker = WaypointWalker(
            self.waypoints, self.adam, p.threshold_N, p.replan_radius_m, p.max_replans_per_segment
        )
        return self.waypoints.copy()

    def start(self, force: np.ndarray) -> Decision:
        assert self.walker is not None  # set by begin_iteration
        return self.walker.start(self._mask * force)

    def observe(self, position: np.ndarray, force: np.ndarray, reached: bool) -> Decision:
        """Path point p_n with measured force F_h (only the learned axes are seen)."""
        assert self.walker is not None  # set by begin_iteration
        return self.walker.observe(position, self._mask * force, reached)

    def finish_waypoint(self, force: np.ndarray) -> Decision:
        """The current end point P* is final without being reached (force: this path point's F_h)."""
        assert self.walker is not None  # set by begin_iteration
        return self.walker.finish(self._mask * force)

    def end_iteration(self) -> IterationSummary:
        """Close iteration t and compute W_{t+1}."""
        w = self.walker
        assert w is not None  # set by begin_iteration
        if self.adam is not None:
            self.adam.end_iteration()
        forces = w.forces(self.params.ilc_force_sample)
        nxt = self._next_waypoints(w.waypoints_star, forces)
        summary = IterationSummary(
            self.iteration,
            w.waypoints,
            w.waypoints_star.copy(),
            forces,
            w.force_function_N,
            w.waypoints_added,
            w.waypoints_moved,
            nxt.copy(),
        )
        self.waypoints = nxt
        return summary

    def _next_waypoints(self, waypoints_star: np.ndarray, forces: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Proposed(WaypointMethod):
    """Adam inside the iteration, waypoint ILC between iterations (Algorithm 1, Eq. 12)."""

    name, uses_adam = "proposed", True

    def _next_waypoints(self, waypoints_star, forces):
        return ilc_update(waypoints_star, forces, self.params.ilc_learning_rate_m_per_N)


class AdamOnly(WaypointMethod):
    """Adam path optimisation of [17]: the optimised waypoints W_t* are the next reference."""

    name, uses_adam = "adam", True

    def _next_waypoints(self, waypoints_star, forces):
        return waypoints_star.copy()


class SpatialIlc(WaypointMethod):
    """Spatial ILC of [14]: a dense, space-indexed reference updated by lambda F between iterations."""

    name = "ilc"

    def _initial(self, waypoints: np.ndarray) -> np.ndarray:
        return resample_polyline(waypoints, self.params.spatial_ilc_spacing_m)

    def _next_waypoints(self, waypoints_star, forces):
        return ilc_update(waypoints_star, forces, self.params.spatial_ilc_learning_rate_m_per_N)


class NoLearning(WaypointMethod):
    """Impedance only: the reference never changes (the experiment's comparison, Fig. 7b)."""

    name = "none"

    def _next_waypoints(self, waypoints_star, forces):
        return waypoints_star.copy()


_METHODS = {cls.name: cls for cls in (Proposed, AdamOnly, SpatialIlc, NoLearning)}


def make_method(name: str, initial_waypoints: np.ndarray, params: LearningParams) -> WaypointMethod:
    """The method called ``name`` (one of METHOD_NAMES) starting from W_0."""
    if name not in _METHODS:
        raise LearningError(f"method = {name!r}: must be one of {METHOD_NAMES}")
    return _METHODS[name](initial_waypoints, params)


def resample_polyline(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points along the polyline through ``points`` at equal arc length, at most ``spacing_m`` apart."""
    if not spacing_m > 0:
        raise LearningError(f"spacing = {spacing_m!r}: must be > 0")
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(1, int(np.ceil(s[-1] / spacing_m - 1e-9)))
    s_new = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(s_new, s, points[:, k]) for k in range(points.shape[1])])
