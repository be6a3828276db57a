"""The controller block: a constant-speed path planner driven by a waypoint learner.

It owns the iteration boundary (docs/paper-notes.md, "What resets between iterations"): an
iteration runs from P_0 to P_N; then the method computes W_{t+1} and the reference returns to
the new P_0 at the return speed (recorded with ``learning = 0``, not counted in metrics).

``progress`` says what moves the reference along W_t while learning (docs/paper-notes.md,
"Who leads"): ``planner`` (the reference moves at the set speed; a re-plan starts a new segment
at that speed), ``hand`` (the measured hand's progress along P_0 -> P_N moves it,
:class:`HandProgressPlanner`: the human leads and re-planning does not hold it back) or
``hand_first`` (hand in the first iteration, planner after).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ComponentError
from ..learning.methods import IterationSummary, WaypointMethod
from ..learning.replanning import DecisionKind
from .planner import ConstantSpeedPlanner, HandProgressPlanner
from .protocol import Component, ComponentDescription, Port

AXES = ("x", "y", "z")
REPLAN_FROM = ("reference", "measured")
PROGRESS = ("planner", "hand_first", "hand")
_INPUT_KEYS = tuple((f"force_{a}_N", f"pos_{a}_m") for a in AXES)


def _description(replan_from: str, progress: str = "planner") -> ComponentDescription:
    pos_start = None if replan_from == "measured" or progress != "planner" else 0.0
    return ComponentDescription(
        kind="controller",
        inputs=tuple(Port(f"force_{a}_N", "N", f"measured interaction force {a}") for a in AXES)
        + tuple(Port(f"pos_{a}_m", "m", f"measured hand position {a}", start=pos_start) for a in AXES),
        outputs=tuple(Port(f"ref_pos_{a}_m", "m", f"reference position {a}") for a in AXES)
        + tuple(Port(f"ref_vel_{a}_m_per_s", "m/s", f"reference velocity {a}") for a in AXES)
        + (
            Port("iteration", "1", "iteration index t (1-based)"),
            Port("learning", "1", "1 while traversing P_0..P_N, 0 while returning"),
            Port("force_function_N", "N", "eps_t so far in this iteration (Eq. 6)"),
        ),
        feedthrough=frozenset(),
        description="constant-speed planner + waypoint learner (Algorithm 1 and baselines)",
    )


@dataclass(frozen=True)
class IterationRecord:
    """One finished iteration: the learner's summary and its time span."""

    summary: IterationSummary
    t_start_s: float
    t_end_s: float

    @property
    def period_s(self) -> float:
        return self.t_end_s - self.t_start_s


class ControllerBlock(Component):
    """Adam+ILC controller block (or a baseline): outputs the reference, reads the force."""

    def __init__(
        self,
        method: WaypointMethod,
        iterations: int,
        speed_m_per_s: float,
        path_point_spacing_m: float,
        return_speed_m_per_s: float,
        step_s: float,
        iteration_timeout_s: float = 3600.0,
        replan_from: str = "reference",
        name: str = "controller",
        progress: str = "planner",
        hand_spacing_m: float | None = None,
    ) -> None:
        super().__init__(name)
        if replan_from not in REPLAN_FROM:
            raise ComponentError(name, None, f"replan_from = {replan_from!r}: must be one of {REPLAN_FROM}")
        if progress not in PROGRESS:
            raise ComponentError(name, None, f"progress = {progress!r}: must be one of {PROGRESS}")
        if progress != "planner" and not (hand_spacing_m is not None and hand_spacing_m > 0):
            raise ComponentError(
                name, None, f"progress = {progress!r} needs hand_spacing_m > 0, got {hand_spacing_m!r}"
            )
        self.description = _description(replan_from, progress)
        self.progress, self.hand_spacing = progress, hand_spacing_m
        self.method, self.iterations = method, int(iterations)
        self.speed, self.spacing, self.return_speed = speed_m_per_s, path_point_spacing_m, return_speed_m_per_s
        self.h = float(step_s)  # the communication step the planner moves in
        self.timeout_s, self.replan_from = iteration_timeout_s, replan_from
        self.records: list[IterationRecord] = []
        self._force = np.zeros(3)
        self._measured = np.zeros(3)
        self._phase = "idle"
        self.hand: HandProgressPlanner | None = None  # set in the iterations the hand's progress drives

    # -- protocol -------------------------------------------------------------------------
    def initialize(self, t0: float) -> None:
        waypoints = self.method.begin_iteration()
        self.planner = ConstantSpeedPlanner(self.speed, self.spacing, self.h, waypoints[0])
        self._hand_for(waypoints)
        self._phase, self._pending_start, self._at_point = "learning", True, False
        self._t_start = t0

    @property
    def reference(self) -> ConstantSpeedPlanner | HandProgressPlanner:
        """What moves the reference now: the hand's progress (hand iterations, until the return) or the planner."""
        return self.hand if self.hand is not None and self._phase != "returning" else self.planner

    def set_inputs(self, values: Mapping[str, float]) -> None:
        for i, (fk, pk) in enumerate(_INPUT_KEYS):
            if fk in values:
                self._force[i] = values[fk]
            if pk in values:
                self._measured[i] = values[pk]

    def get_outputs(self) -> dict[str, float]:
        p, v = self.reference.position.tolist(), self.reference.velocity.tolist()
        eps = self.method.walker.force_function_N if self.method.walker is not None else 0.0
        return {
            "ref_pos_x_m": p[0],
            "ref_pos_y_m": p[1],
            "ref_pos_z_m": p[2],
            "ref_vel_x_m_per_s": v[0],
            "ref_vel_y_m_per_s": v[1],
            "ref_vel_z_m_per_s": v[2],
            "iteration": float(self.method.iteration),
            "learning": 1.0 if self._phase == "learning" else 0.0,
            "force_function_N": eps,
        }

    def do_step(self, t: float, h: float) -> None:
        if abs(h - self.h) > 1e-12 * self.h:
            raise ComponentError(
                self.name, t, f"communication step {h} s differs from the planner's step_s = {self.h} s"
            )
        if self._phase == "learning":
            self._learn(t)
        if self._phase == "learning":
            if t - self._t_start > self.timeout_s:
                raise ComponentError(
                    self.name,
                    t,
                    f"iteration {self.method.iteration} did not reach P_N "
                    f"within iteration_timeout_s = {self.timeout_s} s",
                )
            self._at_point = self.hand.advance(self._measured) if self.hand is not None else self.planner.advance()
        elif self._phase == "returning":
            self.planner.advance()
            if self.planner.segment_done:
                self._begin_iteration(t + h)

    def terminate_requested(self) -> bool:
        return self._phase == "finished"

    # -- iteration logic ------------------------------------------------------------------
    def _point(self) -> np.ndarray:
        return self._measured.copy() if self.replan_from == "measured" else self.reference.position.copy()

    def _learn(self, t: float) -> None:
        if self._pending_start:
            self._pending_start = False
            decision = self.method.start(self._force.copy())
        elif self._at_point:
            self._at_point = False
            decision = self.method.observe(self._point(), self._force.copy(), self.reference.segment_done)
        else:
            return
        if decision.kind is DecisionKind.RETARGET and self.hand is not None:
            assert decision.target is not None  # a RETARGET decision carries its target
            if not self._progress_left(decision.target):
                decision = self.method.finish_waypoint(self._force.copy())
        if decision.kind in (DecisionKind.RETARGET, DecisionKind.NEXT):
            assert decision.target is not None  # RETARGET and NEXT decisions carry a target
            self.reference.plan(decision.target, start=self._point())
        elif decision.kind is DecisionKind.DONE:
            self._end_iteration(t)

    def _progress_left(self, target: np.ndarray) -> bool:
        """Hand progress: is at least half a path-point spacing of progress left from here to ``target``?

        With less, a re-planned segment would move the reference sideways without the hand
        moving on (the stall of the planner reading): P* is then final where it is."""
        hand, spacing = self.hand, self.hand_spacing
        assert hand is not None and spacing is not None  # hand progress: hand_spacing_m was checked in __init__
        return hand.progress(target) - hand.progress(self._point()) >= 0.5 * spacing

    def _hand_for(self, waypoints: np.ndarray) -> None:
        """Use the hand's progress in this iteration (``progress``), along P_0 -> P_N of W_t."""
        hand = self.progress == "hand" or (self.progress == "hand_first" and self.method.iteration == 1)
        self.hand = None
        if hand:
            direction = waypoints[-1] - waypoints[0]
            if not np.linalg.norm(direction) > 0:
                raise ComponentError(self.name, None, "progress = 'hand' needs P_N != P_0 (the task direction)")
            assert self.hand_spacing is not None  # progress != 'planner': checked in __init__
            self.hand = HandProgressPlanner(self.hand_spacing, self.h, self.planner.position, direction)

    def _end_iteration(self, t: float) -> None:
        summary = self.method.end_iteration()
        self.records.append(IterationRecord(summary, self._t_start, t))
        if len(self.records) >= self.iterations:
            self._phase = "finished"
            return
        start = None if self.hand is None else self.hand.position  # the return starts where the reference is
        self._phase = "returning"
        self.planner.plan(summary.next_waypoints[0], start=start, speed_m_per_s=self.return_speed)

    def _begin_iteration(self, t: float) -> None:
        waypoints = self.method.begin_iteration()
        self.planner.speed = self.speed
        self._hand_for(waypoints)
        self._phase, self._pending_start, self._at_point = "learning", True, False
        self._t_start = t
