"""Exact sampled-data model: against the continuous margin and against a direct step-by-step run."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from wpl_mbd.analysis import delays as dl
from wpl_mbd.analysis import margins as mg
from wpl_mbd.analysis import sampled_data as sd
from wpl_mbd.errors import ConfigError

ROBOT = mg.RobotImpedance(0.413, 500.0, 60.0)
MSD = mg.HumanArm(1.5, 20.0, 200.0, 2000.0, 50.0)


@pytest.mark.parametrize("human", [mg.HumanArm(1.5, 15.0, 200.0), MSD], ids=["rigid", "msd"])
def test_critical_robot_force_delay_tends_to_the_continuous_delay_margin(human):
    dm = dl.delay_loops("compliant", ROBOT, human, mg.ForceSensor())["robot_impedance_force"].margins().delay_margin_s
    h = 0.0005
    d = sd.critical_robot_delay_samples(sd.SampledLoop(ROBOT, human, "compliant", h, 100.0), 400)
    # the zero-order hold of the impedance force adds about h/2 of lag: d h in (DM - 2h, DM + h]
    assert dm - 2 * h < d * h <= dm + h


def _direct_run(robot, k, h, rate, delay_s, seconds):
    """Tracking robot + massless spring, step by step: scipy's ZOH, the sensor sampled at `rate`,
    F(t_k - delay) from the forces of earlier steps, held; robot u = -K_p X - K_v V - F_meas."""
    A = np.array([[0.0, 1.0], [-k / robot.mass_kg, 0.0]])
    B = np.array([[0.0], [1.0 / robot.mass_kg]])
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), h, method="zoh")
    x = np.array([1e-3, 0.0])
    every = int(round(1 / (rate * h)))
    n_delay = max(1, int(round(delay_s / h)))
    forces, held, peaks = [], 0.0, []
    for step in range(int(seconds / h)):
        if step % every == 0 and len(forces) >= n_delay:
            held = forces[-n_delay]
        u = -robot.stiffness_N_per_m * x[0] - robot.damping_Ns_per_m * x[1] - held
        forces.append(-k * x[0])
        x = Ad @ x + Bd[:, 0] * u
        peaks.append(abs(x[0]))
    n = len(peaks)
    return max(peaks[n // 2 : 3 * n // 4]), max(peaks[3 * n // 4 :])


def test_sampled_spectral_radius_agrees_with_a_direct_step_by_step_run():
    robot = mg.RobotImpedance(0.468, 500.0, 60.0)
    spring = mg.HumanArm(0.0, 0.0, 20000.0)
    loop = sd.SampledLoop(robot, spring, "tracking", 0.001, 100.0, 0.0)
    crit = sd.critical_sensor_delay_s(loop, 0.1)
    assert crit is not None and 0.005 < crit < 0.05
    for delay, stable in ((crit - 0.002, True), (crit + 0.002, False)):
        assert loop.with_(sensor_delay_s=delay).stable() == stable
        a, b = _direct_run(robot, 20000.0, 0.001, 100.0, delay, 3.0)
        assert (b < a) == stable


def test_compliant_loop_without_sensor_has_period_one_and_a_finite_gain_margin():
    loop = sd.SampledLoop(ROBOT, MSD, "compliant", 0.001, 100.0)
    assert loop.monodromy().shape == (4, 4)
    rho = loop.spectral_radius()
    assert 0.9 < rho < 1.0
    gm = sd.gain_margin(loop, "impedance")
    assert not loop.with_(impedance_gain=1.02 * gm).stable() and loop.with_(impedance_gain=0.98 * gm).stable()


def test_bad_sampled_loop_is_rejected_with_the_key():
    with pytest.raises(ConfigError, match="sensor_rate_Hz"):
        sd.SampledLoop(ROBOT, MSD, "tracking", 0.001, 300.0)
    with pytest.raises(ConfigError, match="exchange"):
        sd.SampledLoop(ROBOT, MSD, exchange="jacobi")
