"""The constant-speed point-to-point planner."""

import numpy as np
import pytest

from wpl_mbd.components.planner import ConstantSpeedPlanner


def run_segment(planner):
    points, positions = [], []
    while not planner.segment_done:
        if planner.advance():
            points.append(planner.position.copy())
        positions.append(planner.position.copy())
    return np.array(points), np.array(positions)


def test_long_segment_moves_at_exactly_the_set_speed_with_points_about_spacing_apart():
    planner = ConstantSpeedPlanner(0.0175, 0.00175, 0.001, np.zeros(3))
    planner.plan(np.array([0.014, 0.0, 0.0]))  # 0.014 m at 0.0175 m/s: 800 steps of 1 ms
    points, positions = run_segment(planner)
    assert len(positions) == 800
    assert np.allclose(np.diff(positions[:, 0]), 0.0175e-3)
    assert planner.velocity[0] == pytest.approx(0.0175)
    assert len(points) == 8 and np.allclose(points[:, 0], 0.00175 * np.arange(1, 9))


def test_short_segment_rounds_the_number_of_steps():
    planner = ConstantSpeedPlanner(0.05, 0.002, 0.04, np.zeros(3))
    planner.plan(np.array([0.0021, 0.0, 0.0]))  # 1.05 steps -> one step, one path point: the end
    points, positions = run_segment(planner)
    assert len(positions) == 1 and len(points) == 1
    assert np.allclose(points[-1], [0.0021, 0.0, 0.0])


def test_one_path_point_per_step_when_spacing_is_speed_times_step():
    planner = ConstantSpeedPlanner(0.05, 0.002, 0.04, np.zeros(3))
    planner.plan(np.array([0.012, 0.016, 0.0]))  # 0.02 m
    hits = [planner.advance() for _ in range(10)]
    assert all(hits) and planner.segment_done
    assert np.linalg.norm(planner.velocity) == pytest.approx(0.05)
    assert np.allclose(planner.position, [0.012, 0.016, 0.0])
    assert planner.advance() is False and not planner.velocity.any()


def test_replanning_starts_from_the_given_point():
    planner = ConstantSpeedPlanner(0.1, 0.01, 0.1, np.zeros(3))
    planner.plan(np.array([1.0, 0.0, 0.0]))
    planner.advance()
    planner.plan(np.array([0.01, 0.5, 0.0]), start=np.array([0.01, 0.0, 0.0]))
    planner.advance()
    assert np.allclose(planner.position, [0.01, 0.01, 0.0])
