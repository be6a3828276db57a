"""The torque level's law from joint states against the DART Sawyer's own law at the same state."""

import numpy as np
import pytest

from wpl_mbd.components.dart_sawyer import DartSawyer
from wpl_mbd.hil.torque_law import ImpedanceLaw

PARAMS = {
    "mode": "compliant",
    "stiffness_xy_N_per_m": 500.0,
    "damping_xy_N_s_per_m": 30.0,
    "start_x_m": 0.0,
    "start_y_m": 0.5,
    "start_z_m": 0.0,
}


def test_law_from_joint_states_equals_the_dart_sawyers():
    robot = DartSawyer("robot", **PARAMS)
    robot.initialize(0.0)
    law = ImpedanceLaw(PARAMS)
    ref, vel = np.array([0.02, 0.51, 0.0]), np.array([0.05, 0.0, 0.0])
    for k in range(150):  # move the arm so that dq (and dJ dq) are not zero
        robot.set_inputs(
            {
                "ref_pos_x_m": ref[0],
                "ref_pos_y_m": ref[1],
                "ref_pos_z_m": ref[2],
                "ref_vel_x_m_per_s": vel[0],
                "ext_force_y_N": 3.0,
            }
        )
        robot.do_step(k * 0.001, 0.001)
    assert np.abs(robot.dq).max() > 1e-3
    expected = robot.control_torque(ref + robot.origin, vel, np.zeros(3), np.zeros(3))
    # the DART Sawyer's dJ dq is DART's classic derivative; ours a forward difference: ~1e-6 relative
    assert law.torque(robot.q, robot.dq, ref, vel) == pytest.approx(expected, rel=1e-6, abs=1e-6)


def test_gain_limits_checked_at_the_command_period():
    from wpl_mbd.errors import ConfigError

    with pytest.raises(ConfigError, match="control_period_s = 0.01"):
        ImpedanceLaw({**PARAMS, "control_period_s": 0.01})  # z stiffness 5000 N/m > 750 N/m at 100 Hz
