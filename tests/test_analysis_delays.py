"""Delay margins that are right for biproper loops, each delay where it acts, checked in the time domain."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from scipy.optimize import brentq

from wpl_mbd.analysis import delays as dl
from wpl_mbd.analysis import margins as mg
from wpl_mbd.analysis.time_domain import simulate_delay_loop

# the scenarios' [analysis] values (models/paper-experiment.toml): H_e = 1 kg below m_h = 1.5 kg
ROBOT_C = mg.RobotImpedance(1.0, 500.0, 60.0)
ROBOT_T = mg.RobotImpedance(1.0, 2000.0, 89.4)
RIGID = mg.HumanArm(1.5, 15.0, 200.0)
MSD = mg.HumanArm(1.5, 20.0, 200.0, 2000.0, 50.0)  # the msd_human FMU's hand on its contact
SENSOR = mg.ForceSensor(100.0, 0.01)


def _sim(P, Q, T, w):
    """Delay-line run over 40 periods of the crossover frequency w, 50 steps per delay."""
    return simulate_delay_loop(P, Q, T, 40 * 2 * math.pi / w, T / 50.0)


def test_scenario_biproper_compliant_loop_has_zero_delay_margin_and_a_loud_warning():
    from wpl_mbd.analysis.from_scenario import analysis_params
    from wpl_mbd.config.scenario import load_scenario

    p = analysis_params(load_scenario("paper-experiment"))
    assert (p.compliant, p.human(200.0)) == (ROBOT_C, RIGID)  # the values this file uses below
    L = mg.interaction_loop("compliant", p.compliant, p.human(200.0), p.sensor())
    m = mg.loop_margins(L)
    assert m.L_inf == pytest.approx(1.5 / 1.0)  # m_h / H_e
    assert m.closed_loop_stable and m.delay_margin_s == 0.0
    assert m.warning.startswith("DELAY MARGIN 0") and "1.5 >= 1" in m.warning
    # the crossover that gave the old 0.079 s is rising: its root moves right to left
    assert [(c.direction, c.destabilising) for c in m.crossovers] == [("rising", False)]
    assert m.crossovers[0].delay_margin_s == pytest.approx(0.0792, abs=5e-4)
    assert m.phase_margin_deg == pytest.approx(ct.stability_margins(L)[1], abs=1e-6)
    # time domain: the delay line at 0.075, 0.079, 0.085 s (the review's runs) and at 2 ms all diverge:
    # neutral roots Re s ~ ln(1.5) / T > 0
    d = dl.delay_loops("compliant", ROBOT_C, RIGID, SENSOR)["human_force"]
    for T in (0.002, 0.075, 0.079, 0.085):
        run = simulate_delay_loop(d.P, d.Q, T, 40 * T, T / 50)
        assert not run.stable and run.growth > 10.0


def _finite_margin_cases():
    cases = []
    for hname, human in (("rigid", RIGID), ("msd", MSD)):
        for mode, robot in (("compliant", ROBOT_C), ("tracking", ROBOT_T)):
            for name, loc in dl.location_margins(mode, robot, human, SENSOR).items():
                m = loc["margins"]
                if 0.0 < m.delay_margin_s < 1.0:
                    cases.append(
                        pytest.param(
                            loc["P"], loc["Q"], m.delay_margin_s, m.delay_crossover_rad_s, id=f"{hname}-{mode}-{name}"
                        )
                    )
    return cases


@pytest.mark.parametrize("P,Q,dm,w", _finite_margin_cases())
def test_time_domain_is_stable_just_below_and_unstable_just_above_each_reported_delay_margin(P, Q, dm, w):
    assert _sim(P, Q, 0.9 * dm, w).stable
    assert not _sim(P, Q, 1.1 * dm, w).stable


def test_delay_margin_comes_from_the_falling_crossover_by_hand():
    # L = 6 s / ((s + 1)(s + 4)): |L| = 6 w / sqrt((1 + w^2)(16 + w^2)) rises through 1, then falls
    num, den = [6.0, 0.0], [1.0, 5.0, 4.0]
    L = ct.tf(num, den)
    mag = lambda w: 6 * w / math.sqrt((1 + w * w) * (16 + w * w))  # noqa: E731
    w1, w2 = brentq(lambda w: mag(w) - 1, 1e-3, 2.0), brentq(lambda w: mag(w) - 1, 2.0, 100.0)
    phase = lambda w: math.pi / 2 - math.atan(w) - math.atan(w / 4)  # noqa: E731
    m = mg.loop_margins(L)
    assert [c.direction for c in m.crossovers] == ["rising", "falling"]
    assert [c.frequency_rad_s for c in m.crossovers] == pytest.approx([w1, w2], rel=1e-8)
    pm2 = math.degrees(math.pi + phase(w2))
    assert m.delay_margin_s == pytest.approx(math.radians(pm2) / w2, rel=1e-8)
    assert m.delay_crossover_rad_s == pytest.approx(w2, rel=1e-8)
    assert m.phase_margin_deg == pytest.approx(ct.stability_margins(L)[1], abs=1e-6)
    assert _sim(den, num, 0.9 * m.delay_margin_s, w2).stable
    assert not _sim(den, num, 1.1 * m.delay_margin_s, w2).stable


def test_crossovers_above_the_sensor_nyquist_frequency_are_flagged():
    L = mg.interaction_loop("tracking", ROBOT_T, RIGID, SENSOR)
    m = mg.loop_margins(L, nyquist_rad_s=math.pi * 100.0)
    above = [c.frequency_rad_s for c in m.crossovers if c.above_nyquist]
    assert above and min(above) > math.pi * 100.0
    assert any(c.frequency_rad_s == pytest.approx(1077.9, rel=1e-3) for c in m.crossovers)  # the review's 172 Hz
    assert m.L_inf == pytest.approx(3.0, rel=1e-6) and m.delay_margin_s == 0.0  # 1.5 x |1 - S(j inf)| = 2


def test_pm_agrees_with_python_control_on_every_interaction_loop():
    for human in (RIGID, MSD, RIGID.with_stiffness(5000.0)):
        for mode, robot in (("compliant", ROBOT_C), ("tracking", ROBOT_T)):
            L = mg.interaction_loop(mode, robot, human, SENSOR)
            pm_ct = ct.stability_margins(L)[1]
            m = mg.loop_margins(L)
            if math.isfinite(m.phase_margin_deg):
                assert -180.0 < m.phase_margin_deg <= 180.0
                assert m.phase_margin_deg == pytest.approx(pm_ct, abs=1e-4)


def test_msd_human_contact_makes_the_loop_strictly_proper():
    Zn, Zd = MSD.impedance()
    # Z_h = (50 s + 2000)(1.5 s^2 + 20 s + 200) / (1.5 s^2 + 70 s + 2200), by hand
    assert np.allclose(Zn, np.polymul([50.0, 2000.0], [1.5, 20.0, 200.0]))
    assert np.allclose(Zd, [1.5, 70.0, 2200.0])
    light = mg.RobotImpedance(0.413, 500.0, 60.0)  # the DART Sawyer's smallest Lambda eigenvalue on the path
    m = mg.loop_margins(mg.interaction_loop("compliant", light, MSD, SENSOR))
    assert m.L_inf == 0.0 and 0.0 < m.delay_margin_s < 1.0
