"""Algorithm 1's recursive re-planning, run online: it ends for any R > 0."""

import numpy as np
import pytest

from wpl_mbd.components.planner import ConstantSpeedPlanner
from wpl_mbd.geometry import SinusoidPath
from wpl_mbd.learning.adam import AdamParams, AdamWaypointOptimiser
from wpl_mbd.learning.replanning import DecisionKind, WaypointWalker

PATH = SinusoidPath(0.2, 10 * np.pi / 3, 4 * np.pi / 3, 0.44, -0.7, -0.1, 0.0)
W0 = np.column_stack([np.linspace(-0.7, -0.1, 31), np.full(31, 0.44), np.zeros(31)])


def adam():
    optimiser = AdamWaypointOptimiser(AdamParams())
    optimiser.begin_iteration(1)
    return optimiser


def spring(pos):
    return 10.0 * (PATH.same_x_point(pos) - pos)


def traverse(walker, force_of, spacing=0.002, max_points=10**6):
    """Drive the walker with a planner that stops on every path point; returns the path points visited."""
    planner = ConstantSpeedPlanner(spacing, spacing, 1.0, walker.waypoints[0])
    decision = walker.start(force_of(planner.position))
    planner.plan(decision.target)
    for n in range(max_points):
        while not planner.advance():
            pass
        decision = walker.observe(planner.position, force_of(planner.position), planner.segment_done)
        if decision.kind is DecisionKind.DONE:
            return n + 1
        if decision.kind in (DecisionKind.RETARGET, DecisionKind.NEXT):
            planner.plan(decision.target)
    raise AssertionError("the traversal did not end")


@pytest.mark.parametrize("radius", [1e-9, 1e-6, 1e-4, 0.002, 0.05, 1.0, 100.0])
def test_recursion_ends_with_the_spring_human_for_any_radius(radius):
    walker = WaypointWalker(W0, adam(), 1.0, radius, max_replans_per_segment=10**6)
    visited = traverse(walker, spring)
    assert walker.index == len(W0)
    assert walker.force_function_N > 0 and walker.waypoints_added > 0
    # every final waypoint is within the force band |F| <= f_tau or was accepted within R of the robot
    assert visited < 10**5


@pytest.mark.parametrize("radius", [1e-9, 0.002, 1.0])
def test_recursion_ends_under_an_adversarial_force_through_the_replan_bound(radius):
    # a force that never drops below f_tau would make the paper's recursion endless;
    # the bound max_replans_per_segment ends each segment after that many Adam updates
    max_replans = 7
    walker = WaypointWalker(W0, adam(), 1.0, radius, max_replans)
    traverse(walker, lambda pos: np.array([0.0, 5.0, 0.0]))
    assert walker.index == len(W0)
    assert walker.waypoints_added <= (len(W0) - 1) * max_replans


def test_large_radius_accepts_p_star_at_once():
    # R larger than any Adam step: every trigger makes P* final at once (Algorithm 1 line 29)
    walker = WaypointWalker(W0, adam(), 1.0, 1.0, 100)
    traverse(walker, spring)
    assert walker.waypoints_added == walker.waypoints_moved


def test_force_function_is_eq6_sum_over_path_points_at_or_above_threshold():
    walker = WaypointWalker(W0, None, 1.0, 0.002, 10)
    forces = [np.array([0.0, 0.5, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([3.0, 4.0, 0.0])]
    walker.start(np.zeros(3))
    for f in forces:
        walker.observe(W0[0], f, reached=False)
    assert walker.force_function_N == pytest.approx(1.0 + 5.0)


def test_without_adam_waypoints_stay_and_arrival_forces_are_kept():
    walker = WaypointWalker(W0, None, 1.0, 0.002, 10)
    traverse(walker, spring)
    assert np.array_equal(walker.waypoints_star, W0)
    expected = np.array([spring(p) for p in W0])
    assert np.allclose(walker.arrival_forces, expected, atol=1e-12)
