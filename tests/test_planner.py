"""The constant-speed point-to-point planner."""

import numpy as np
import pytest

from wpl_mbd.components.planner import ConstantSpeedPlanner


def test_path_points_are_round_length_over_spacing_and_end_on_the_end():
    planner = ConstantSpeedPlanner(0.1, 0.002, np.zeros(3))
    planner.plan(np.array([0.0101, 0.0, 0.0]))  # 5.05 spacings -> 5 path points
    points = []
    while not planner.segment_done:
        if planner.advance(0.001):
            points.append(planner.position.copy())
    assert len(points) == 5
    assert np.allclose(points[-1], [0.0101, 0.0, 0.0])
    assert np.allclose(np.diff(np.array(points)[:, 0]), 0.0101 / 5)


def test_speed_never_exceeds_the_set_speed_and_stops_on_points():
    planner = ConstantSpeedPlanner(0.05, 0.003, np.zeros(3))
    planner.plan(np.array([0.03, 0.04, 0.0]))
    h, previous = 0.01, planner.position.copy()
    while not planner.segment_done:
        planner.advance(h)
        assert np.linalg.norm(planner.position - previous) <= 0.05 * h * (1 + 1e-9)
        previous = planner.position.copy()
    assert np.allclose(planner.position, [0.03, 0.04, 0.0])


def test_exactly_one_path_point_per_step_when_spacing_is_speed_times_step():
    planner = ConstantSpeedPlanner(0.05, 0.002, np.zeros(3))
    planner.plan(np.array([0.02, 0.0, 0.0]))
    hits = [planner.advance(0.04) for _ in range(10)]
    assert all(hits) and planner.segment_done
    assert planner.velocity[0] == pytest.approx(0.05)
