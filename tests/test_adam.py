"""Adam waypoint optimiser (Eq. 7-11) against hand computations."""

import math

import numpy as np
import pytest

from wpl_mbd.errors import LearningError
from wpl_mbd.learning.adam import AdamParams, AdamWaypointOptimiser, adam_displacement, bias_correct


def test_first_update_of_iteration_one_by_hand():
    # F = (0, 1.5, 0), t = 1, m_0 = v_0 = 0:
    # m = 0.1 * 1.5 = 0.15; v = 0.001 * 2.25 = 0.00225; m_hat = 0.15 / 0.1 = 1.5; v_hat = 0.00225 / 0.001 = 2.25
    # step_y = 0.01 * 1.5 / (sqrt(2.25) + 1e-8) = 0.015 / 1.50000001
    adam = AdamWaypointOptimiser(AdamParams())
    adam.begin_iteration(1)
    step = adam.step(np.array([0.0, 1.5, 0.0]))
    assert step[0] == 0.0 and step[2] == 0.0
    assert step[1] == pytest.approx(0.015 / 1.50000001, rel=1e-12)


def test_second_iteration_uses_carried_mean_moments_and_t_by_hand():
    adam = AdamWaypointOptimiser(AdamParams())
    adam.begin_iteration(1)
    adam.step(np.array([0.0, 2.0, 0.0]))  # m_1 = 0.2, v_1 = 0.004
    adam.step(np.array([0.0, 0.0, 0.0]))  # m_1 = 0, v_1 = 0
    adam.end_iteration()  # "average of all m_t": m = 0.1, v = 0.002
    assert adam.m[1] == pytest.approx(0.1) and adam.v[1] == pytest.approx(0.002)
    adam.begin_iteration(2)
    step = adam.step(np.array([0.0, -2.0, 0.0]))
    # m_2 = 0.9 * 0.1 - 0.1 * 2 = -0.11; v_2 = 0.999 * 0.002 + 0.001 * 4 = 0.005998
    # m_hat = -0.11 / (1 - 0.81) = -0.578947368...; v_hat = 0.005998 / (1 - 0.998001) = 3.00050025...
    m_hat, v_hat = -0.11 / 0.19, 0.005998 / 0.001999
    assert step[1] == pytest.approx(0.01 * m_hat / (math.sqrt(v_hat) + 1e-8), rel=1e-12)
    assert step[1] == pytest.approx(-0.0033422, abs=1e-7)


def test_per_update_moments_run_from_update_to_update():
    adam = AdamWaypointOptimiser(AdamParams(moments="per_update"))
    adam.begin_iteration(1)
    adam.step(np.array([1.0, 0.0, 0.0]))
    step = adam.step(np.array([3.0, 0.0, 0.0]))
    # m = 0.9*0.1 + 0.1*3 = 0.39; v = 0.999*0.001 + 0.001*9 = 0.009999; k = 2
    m_hat, v_hat = 0.39 / 0.19, 0.009999 / (1 - 0.999**2)
    assert step[0] == pytest.approx(0.01 * m_hat / (math.sqrt(v_hat) + 1e-8), rel=1e-12)


def test_per_update_reset_restarts_moments_each_iteration():
    adam = AdamWaypointOptimiser(AdamParams(moments="per_update", reset_each_iteration=True))
    adam.begin_iteration(1)
    first = adam.step(np.array([1.0, 0.0, 0.0]))
    adam.begin_iteration(2)
    again = adam.step(np.array([1.0, 0.0, 0.0]))
    assert np.array_equal(first, again)


def test_epsilon_inside_or_outside_the_square_root():
    # m_hat = v_hat = 1 with a large epsilon 0.25 makes the readings differ visibly
    m, v = np.array([1.0]), np.array([1.0])
    assert adam_displacement(m, v, 0.01, 0.25, "outside")[0] == pytest.approx(0.01 / 1.25)
    assert adam_displacement(m, v, 0.01, 0.25, "inside")[0] == pytest.approx(0.01 / math.sqrt(1.25))


def test_carry_last_keeps_the_last_update():
    adam = AdamWaypointOptimiser(AdamParams(carry="last"))
    adam.begin_iteration(1)
    adam.step(np.array([2.0, 0.0, 0.0]))
    adam.step(np.array([1.0, 0.0, 0.0]))
    adam.end_iteration()
    assert adam.m[0] == pytest.approx(0.1) and adam.v[0] == pytest.approx(0.001)


def test_bias_correction_needs_t_at_least_one():
    with pytest.raises(LearningError, match="t >= 1"):
        bias_correct(np.zeros(1), np.zeros(1), 0.9, 0.999, 0)


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("beta1", 1.0, "beta1 = 1.0: must be in [0, 1)"),
        ("alpha_m", 0.0, "alpha_m = 0.0: must be > 0"),
        ("moments", "sometimes", "moments = 'sometimes': must be one of ('per_iteration', 'per_update')"),
    ],
)
def test_bad_parameters_are_rejected(field, value, message):
    with pytest.raises(LearningError) as info:
        AdamParams(**{field: value})
    assert str(info.value) == message
