"""Interaction-loop margins (python-control) and the analysis report."""

from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest
from scipy.optimize import brentq

from wpl_mbd.analysis import margins as mg
from wpl_mbd.analysis.report import AnalysisParams, analyze, to_jsonable

# ---------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("k,tau,T", [(2.0, 1.0, 0.1), (3.0, 0.5, 0.05), (10.0, 0.2, 0.01)])
def test_first_order_plus_delay_closed_form(k, tau, T):
    L = ct.tf([k], [tau, 1.0]) * mg.delay_tf(T, 5)
    m = mg.loop_margins(L)
    wc = math.sqrt(k * k - 1) / tau
    pm = math.pi - math.atan(wc * tau) - wc * T
    assert m.gain_crossover_rad_s == pytest.approx(wc, rel=1e-9)  # Pade is all-pass
    assert m.phase_margin_deg == pytest.approx(math.degrees(pm), abs=0.05)
    assert m.delay_margin_s == pytest.approx(pm / wc, rel=2e-3)
    # gain margin: phase crossover atan(w tau) + w T = pi, GM = sqrt(1 + (w tau)^2) / k
    wp = brentq(lambda w: math.atan(w * tau) + w * T - math.pi, 1e-6, 1e4)
    gm = math.sqrt(1 + (wp * tau) ** 2) / k
    assert m.phase_crossover_rad_s == pytest.approx(wp, rel=1e-2)
    assert m.gain_margin == pytest.approx(gm, rel=2e-2)
    assert m.closed_loop_stable


@pytest.mark.parametrize("k,tau", [(2.0, 1.0), (4.0, 0.1)])
def test_gain_margin_third_order_by_hand(k, tau):
    # L = k / (tau s + 1)^3: phase -180 deg at w tau = sqrt(3), |L| = k / 8 there
    L = ct.tf([k], np.polymul(np.polymul([tau, 1], [tau, 1]), [tau, 1]))
    m = mg.loop_margins(L)
    assert m.phase_crossover_rad_s == pytest.approx(math.sqrt(3) / tau, rel=1e-9)
    assert m.gain_margin == pytest.approx(8.0 / k, rel=1e-9)
    assert m.gain_margin_dB == pytest.approx(20 * math.log10(8.0 / k), rel=1e-9)
    gm_ct, pm_ct, *_ = ct.stability_margins(L)
    assert m.gain_margin == pytest.approx(gm_ct, rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm_ct, rel=1e-6)


def test_infinite_margins():
    m = mg.loop_margins(ct.tf([0.5], [1.0, 1.0]))
    assert math.isinf(m.gain_margin) and math.isinf(m.phase_margin_deg) and math.isinf(m.delay_margin_s)
    d = to_jsonable(m.to_dict())
    assert d["gain_margin_dB"] == "inf" and d["phase_crossover_rad_s"] is None
    assert json.loads(json.dumps(d))["delay_margin_s"] == "inf"


# ---------------------------------------------------------------------------- interaction loops

ROBOT_C = mg.RobotImpedance(4.0, 0.0, 20.0)
ROBOT_T = mg.RobotImpedance(4.0, 1000.0, 90.0)
HUMAN = mg.HumanArm(1.5, 15.0, 10.0)
SENSOR = mg.ForceSensor(100.0, 0.010, 5)


def test_loop_definitions_match_direct_formulas():
    tau = SENSOR.effective_delay_s
    assert tau == pytest.approx(0.015)
    num, den = ct.pade(tau, 5)
    for w in (0.3, 5.0, 80.0, 700.0):
        s = 1j * w
        Y = 1 / (4.0 * s**2 + 20.0 * s + 0.0)
        Yt = 1 / (4.0 * s**2 + 90.0 * s + 1000.0)
        Z = 1.5 * s**2 + 15.0 * s + 10.0
        S = np.polyval(num, s) / np.polyval(den, s)
        Lc = mg.interaction_loop("compliant", ROBOT_C, HUMAN, SENSOR)
        Lt = mg.interaction_loop("tracking", ROBOT_T, HUMAN, SENSOR)
        La = mg.interaction_loop("compliant", ROBOT_C, HUMAN, SENSOR, compliant_uses_measured_force=True)
        assert complex(Lc(s)) == pytest.approx(Y * Z, rel=1e-9)
        assert complex(Lt(s)) == pytest.approx(Yt * (1 - S) * Z, rel=1e-7)
        assert complex(La(s)) == pytest.approx(Y * Z * S, rel=1e-9)
    # a perfect sensor cancels the human completely in tracking mode: L = 0, infinite margins
    ideal = mg.ForceSensor(math.inf, 0.0)
    m = mg.mode_margins("tracking", ROBOT_T, HUMAN, ideal)
    assert math.isinf(m.phase_margin_deg) and math.isinf(m.gain_margin) and m.closed_loop_stable


def test_compliant_margins_by_hand():
    # L = Z_h / (H s^2 + K_v s), the sensor is not in the loop: |L(jw)| = 1 solved by hand
    def mag2(w):
        return ((10 - 1.5 * w * w) ** 2 + (15 * w) ** 2) / ((4 * w * w) ** 2 + (20 * w) ** 2)

    wc = brentq(lambda w: mag2(w) - 1, 1e-3, 1e3)
    L = complex((1.5 * (1j * wc) ** 2 + 15j * wc + 10) / (4 * (1j * wc) ** 2 + 20j * wc))
    pm = math.degrees(math.pi + np.angle(L))
    m = mg.mode_margins("compliant", ROBOT_C, HUMAN, SENSOR)
    assert m.gain_crossover_rad_s == pytest.approx(wc, rel=1e-8)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    assert m.delay_margin_s == pytest.approx(math.radians(pm) / wc, rel=1e-6)
    assert math.isinf(m.gain_margin)  # phase never reaches -180 deg
    # the sensor delay does not enter the physical compliant loop
    m2 = mg.mode_margins("compliant", ROBOT_C, HUMAN, SENSOR.with_delay(0.2))
    assert m2.phase_margin_deg == pytest.approx(m.phase_margin_deg)


def test_delay_margin_predicts_instability():
    # stiff arm on the compliant robot: finite delay margin; inserting 0.9 DM keeps it stable,
    # 1.1 DM destabilises (independent check of DM = PM / omega_c via closed-loop poles)
    human = HUMAN.with_stiffness(5000.0)
    L = mg.interaction_loop("compliant", ROBOT_C, human, SENSOR)
    m = mg.loop_margins(L)
    assert 0 < m.delay_margin_s < 0.1
    for f, stable in ((0.9, True), (1.1, False)):
        Ld = L * mg.delay_tf(f * m.delay_margin_s, 7)
        n, d = np.squeeze(Ld.num[0][0]), np.squeeze(Ld.den[0][0])
        poles = np.roots(np.polyadd(d, n))
        assert bool(np.all(poles.real < 0)) == stable


def test_tracking_sensor_delay_destabilises_stiff_arm():
    human = HUMAN.with_stiffness(5000.0)
    crit = mg.critical_sensor_delay("tracking", ROBOT_T, human, SENSOR, max_delay_s=0.3)
    assert 0.05 < crit < 0.3
    before = mg.mode_margins("tracking", ROBOT_T, human, SENSOR.with_delay(0.9 * crit))
    after = mg.mode_margins("tracking", ROBOT_T, human, SENSOR.with_delay(1.1 * crit))
    assert before.closed_loop_stable and before.gain_margin_dB > 0
    assert not after.closed_loop_stable and after.gain_margin_dB < 0
    # the soft paper arm (10 N/m) stays stable: |L| < 1 at every frequency (small gain)
    assert math.isinf(mg.critical_sensor_delay("tracking", ROBOT_T, HUMAN, SENSOR, max_delay_s=0.3))
    sweep = mg.sweep_sensor_delay("tracking", ROBOT_T, human, SENSOR, [0.0, 0.05, 0.2])
    assert [s.closed_loop_stable for s in sweep] == [True, True, False]
    ks = mg.sweep_human_stiffness("compliant", ROBOT_C, HUMAN, SENSOR, [10.0, 100.0, 1000.0])
    pms = [s.phase_margin_deg for s in ks]
    assert pms[0] > pms[1] > pms[2] > 0


# ---------------------------------------------------------------------------- report


def test_analyze_paper_defaults(tmp_path):
    res = analyze(AnalysisParams(K_h_interval=(5.0, 20.0)), tmp_path)
    data = json.loads((tmp_path / "analysis.json").read_text())
    for key in (
        "lambda_Kh",
        "converges",
        "contraction_per_iteration",
        "lambda_range",
        "gain_margin_dB",
        "phase_margin_deg",
        "delay_margin_s",
        "robust",
        "noise_floor",
        "dead_zone",
    ):
        assert key in data
    assert data["lambda_Kh"] == pytest.approx(0.15)
    assert data["converges"] is True
    assert data["contraction_per_iteration"] == pytest.approx(0.85)
    assert data["lambda_range"] == pytest.approx([0.0, 0.2])
    assert data["robust"]["lambda_range"] == pytest.approx([0.0, 0.1])
    assert data["robust"]["worst_case_contraction"] == pytest.approx(0.925, abs=1e-7)
    assert data["dead_zone"]["residual_norm_m"] == pytest.approx(0.1)
    assert data["noise_floor"]["stationary_variance_m2"] == pytest.approx(0.015 * 0.01 / (10 * 1.85))
    # tracking mode with K_h = 10 N/m: |L| < 1 everywhere, infinite margins serialised as "inf"
    assert data["phase_margin_deg"] == "inf" and math.isinf(res["phase_margin_deg"])
    assert isinstance(data["margins"]["compliant"]["phase_margin_deg"], float)
    assert data["eq17"]["scalar_identity_holds"] is True
    for f in data["figures"]:
        assert (tmp_path / f).stat().st_size > 1000
    md = (tmp_path / "report.md").read_text()
    assert "DOES NOT CONVERGE" not in md


def test_analyze_divergent_report_is_loud(tmp_path):
    p = AnalysisParams(lambda_=0.25, K_h=[[10.0, 2.0], [2.0, 8.0]], n_iterations=10)
    res = analyze(p, tmp_path)
    assert res["converges"] is False and res["contraction_per_iteration"] >= 1
    md = (tmp_path / "report.md").read_text()
    assert "## !!! DOES NOT CONVERGE !!!" in md
    assert res["lambda_range"][1] == pytest.approx(2 / np.linalg.eigvalsh([[10.0, 2.0], [2.0, 8.0]])[-1])
    data = json.loads((tmp_path / "analysis.json").read_text())
    assert data["noise_floor"]["rms_norm_m"] == "inf"


def test_phase_margin_is_the_standard_one_and_a_rising_biproper_crossover_gives_no_delay_margin():
    # L = Z_h Y = (1.5 s^2 + 15 s + 200) / (s^2 + 60 s + 500): |L| rises from 0.4 to 1.5 (biproper,
    # |L(j inf)| = 1.5 >= 1): PM = 180 + arg L in (-180, 180], and every delay destabilises (DM = 0)
    import control as ct
    from scipy.optimize import brentq

    from wpl_mbd.analysis.margins import loop_margins

    num, den = [1.5, 15.0, 200.0], [1.0, 60.0, 500.0]
    L = ct.tf(num, den)

    def resp(w):
        s = 1j * w
        return np.polyval(num, s) / np.polyval(den, s)

    wc = brentq(lambda w: abs(resp(w)) - 1.0, 1e-3, 1e4)
    pm = 180.0 + np.degrees(np.angle(resp(wc)))
    pm = pm - 360.0 if pm > 180.0 else pm
    m = loop_margins(L)
    assert m.closed_loop_stable and -180.0 < pm < 0.0
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    assert m.phase_margin_deg == pytest.approx(ct.stability_margins(L)[1], abs=1e-6)
    assert m.gain_crossover_rad_s == pytest.approx(wc, rel=1e-6)
    assert m.L_inf == pytest.approx(1.5)
    assert [c.direction for c in m.crossovers] == ["rising"]
    assert m.delay_margin_s == 0.0 and "DELAY MARGIN 0" in m.warning
