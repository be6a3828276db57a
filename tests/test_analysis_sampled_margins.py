"""Discrete-time phase margin of the exact sampled-data loop: against python-control on the same
discrete system, against the monodromy, and in the time domain (a delay line, step by step)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy import optimize, signal

from wpl_mbd.analysis import margins as mg
from wpl_mbd.analysis import sampled_data as sd
from wpl_mbd.analysis import sampled_margins as sm

COMPLIANT = mg.RobotImpedance(1.66, 500.0, 60.0)
TRACKING = mg.RobotImpedance(1.66, 1000.0, 90.0)
RIGID = mg.HumanArm(1.5, 20.0, 200.0)
MSD = mg.HumanArm(1.5, 20.0, 200.0, 2000.0, 50.0)
SPRING = mg.HumanArm(0.0, 0.0, 20000.0)

LOOPS = {
    "compliant-rigid": sd.SampledLoop(COMPLIANT, RIGID, "compliant", 0.001, 100.0),
    "compliant-msd": sd.SampledLoop(COMPLIANT, MSD, "compliant", 0.001, 100.0),
    "tracking-spring": sd.SampledLoop(TRACKING, SPRING, "tracking", 0.001, 100.0, 0.01),
    "tracking-msd": sd.SampledLoop(TRACKING, MSD, "tracking", 0.001, 100.0, 0.01),
}


@pytest.mark.parametrize("name", LOOPS)
def test_open_loop_closed_reproduces_the_monodromy(name):
    loop = LOOPS[name]
    A, B, C, _, _ = loop.open_loop()
    ev = np.sort(np.abs(np.linalg.eigvals(A - B @ C)))[::-1]
    em = np.sort(np.abs(np.linalg.eigvals(loop.monodromy())))[::-1]
    assert np.allclose(ev, em[: ev.size], atol=1e-9)


def _independent_phase_margins(sys, dt):
    """Every |L| = 1 crossing of python-control's own evaluation of the discrete system at
    z = e^(j w dt), on a dense grid to the Nyquist frequency, refined by brentq: (w, PM in deg)."""

    def mag(x):
        return abs(complex(sys(np.exp(1j * x * dt)))) - 1.0

    wn = math.pi / dt
    w = np.concatenate([np.logspace(math.log10(wn) - 5, math.log10(wn), 20000)[:-1], [wn]])
    m = np.abs(np.asarray(sys(np.exp(1j * w * dt))).ravel()) - 1.0
    out = []
    for i in np.nonzero(np.sign(m[:-1]) * np.sign(m[1:]) < 0)[0]:
        wc = optimize.brentq(mag, w[i], w[i + 1], xtol=1e-13 * w[i + 1])
        phase = math.degrees(np.angle(complex(sys(np.exp(1j * wc * dt)))))
        out.append((wc, float(np.remainder(phase, 360.0) - 180.0)))
    return out


@pytest.mark.parametrize("name", LOOPS)
def test_phase_margin_agrees_with_python_control_on_the_discrete_system(name):
    loop = LOOPS[name]
    r = sm.discrete_margins(loop)
    sys = control.ss(*loop.open_loop())
    gm, pm, _, wpc, wgc, _ = control.stability_margins(sys)
    # the reference: the crossings of |L(e^(j w dt))| = 1 of python-control's evaluation of the
    # state-space system (not our frequency_response), found by brentq on a 20000-point grid;
    # python-control's headline PM comes from polynomial roots in (z, 1/z), whose accuracy depends
    # on its version (0.10.2 reports a crossover of the compliant msd loop where |L| = 0.980), so
    # it is not the reference
    ref = _independent_phase_margins(sys, loop.open_loop()[4])
    if not ref:
        assert math.isinf(r["phase_margin_deg"]) and not r["crossovers"]
        assert math.isinf(pm)
    else:
        assert len(r["crossovers"]) == len(ref)
        for c, (w_ref, pm_ref) in zip(r["crossovers"], ref, strict=True):
            assert c["w_rad_s"] == pytest.approx(w_ref, rel=1e-8)
            assert c["phase_margin_deg"] == pytest.approx(pm_ref, abs=1e-6)
        w_head, pm_head = min(ref, key=lambda c: abs(c[1]))
        assert r["phase_margin_deg"] == pytest.approx(pm_head, abs=1e-6)
        assert r["crossover_rad_s"] == pytest.approx(w_head, rel=1e-8)
        # python-control's FRD route (brentq-free interpolation of a given response) is the defined
        # one on a response: on a dense grid of the reference evaluation it agrees to its grid
        A, B, C, D, dt = loop.open_loop()
        w = np.linspace(1e-2, math.pi / dt, 4001)
        frd = control.frd(np.asarray(sys(np.exp(1j * w * dt))).ravel(), w)
        _, pm_f, _, _, wgc_f, _ = control.stability_margins(frd)
        assert pm_head == pytest.approx(pm_f, abs=1e-3)
        assert w_head == pytest.approx(wgc_f, rel=1e-4)
        assert r["crossover_rad_s"] < r["nyquist_rad_s"]
    # gain margin: python-control's headline where it reports one; at the Nyquist end (z = -1, which its
    # polynomial search leaves out) 1/|L(-1)| from python-control's own evaluation; and in every case the
    # factor at which the monodromy's spectral radius reaches 1 (bisection, a second method)
    if not math.isinf(gm):
        assert r["gain_margin"] == pytest.approx(gm, rel=1e-9)
    else:
        assert r["phase_crossover_rad_s"] == pytest.approx(r["nyquist_rad_s"])
        assert r["gain_margin"] == pytest.approx(1 / abs(sys(-1.0)), rel=1e-9)
    which = "measured" if loop.mode == "tracking" else "impedance"
    assert r["gain_margin"] == pytest.approx(sd.gain_margin(loop, which), rel=1e-7)


def _run_compliant(robot, human, h, d, seconds):
    """Robot + rigid human, step by step (scipy ZOH), u_k = -(K_p X + K_v V)_(k-d); envelope
    ratio of the last two 10 s windows of |X|."""
    M = robot.mass_kg + human.mass_kg
    A = np.array([[0.0, 1.0], [-human.stiffness_N_per_m / M, -human.damping_Ns_per_m / M]])
    B = np.array([[0.0], [1.0 / M]])
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), h, method="zoh")
    a11, a12, a21, a22, b1, b2 = Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1], Bd[0, 0], Bd[1, 0]
    kp, kv = robot.stiffness_N_per_m, robot.damping_Ns_per_m
    x, v = 1e-3, 0.0
    line = [0.0] * d
    n = int(seconds / h)
    w = int(10.0 / h)
    peaks = [0.0, 0.0]
    for k in range(n):
        f = -(kp * x + kv * v)
        line.append(f)
        u = line.pop(0)
        x, v = a11 * x + a12 * v + b1 * u, a21 * x + a22 * v + b2 * u
        if k >= n - 2 * w:
            i = 0 if k < n - w else 1
            peaks[i] = max(peaks[i], abs(x))
    return peaks[1] / peaks[0]


def test_compliant_delay_equal_to_the_phase_margin_reaches_the_boundary_within_one_sample():
    loop = LOOPS["compliant-rigid"]
    r = sm.discrete_margins(loop)
    d_star = r["delay_margin_samples"]  # PM / (w_c T): 86.9 deg at 22.1 rad/s, 68.5 samples
    assert d_star == pytest.approx(math.radians(r["phase_margin_deg"]) / (r["crossover_rad_s"] * 0.001))
    lo, hi = math.floor(d_star), math.ceil(d_star)
    assert _run_compliant(COMPLIANT, RIGID, 0.001, lo, 60.0) < 1.0  # decays
    assert _run_compliant(COMPLIANT, RIGID, 0.001, hi, 60.0) > 1.0  # grows
    assert sd.critical_robot_delay_samples(loop) == hi


def _run_tracking(robot, k, h, rate, delay_s, seconds):
    """Tracking robot + massless spring, step by step; the sensor samples F(t_k - delay) at `rate`
    and holds it; u = -K_p X - K_v V - F_meas. Envelope ratio of the last two 5 s windows."""
    A = np.array([[0.0, 1.0], [-k / robot.mass_kg, 0.0]])
    B = np.array([[0.0], [1.0 / robot.mass_kg]])
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), h, method="zoh")
    x = np.array([1e-3, 0.0])
    every = int(round(1 / (rate * h)))
    n_delay = int(round(delay_s / h))
    forces, held = [], 0.0
    n = int(seconds / h)
    w = int(5.0 / h)
    peaks = [0.0, 0.0]
    for step in range(n):
        if step % every == 0 and len(forces) >= n_delay:
            held = forces[-n_delay]
        u = -robot.stiffness_N_per_m * x[0] - robot.damping_Ns_per_m * x[1] - held
        forces.append(-k * x[0])
        x = Ad @ x + Bd[:, 0] * u
        if step >= n - 2 * w:
            peaks[0 if step < n - w else 1] = max(peaks[0 if step < n - w else 1], abs(x[0]))
    return peaks[1] / peaks[0]


def test_tracking_extra_sensor_periods_equal_to_the_phase_margin_reach_the_boundary_within_one_sample():
    loop = LOOPS["tracking-spring"]
    r = sm.discrete_margins(loop)
    # two crossovers: |L| rising at 27 rad/s (PM -30.5 deg: more lag moves the root inwards) and
    # falling at 145 rad/s (PM 101.5 deg): the delay margin comes from the falling one
    dirs = [c["direction"] for c in r["crossovers"]]
    assert dirs == ["rising", "falling"]
    d_star = r["delay_margin_samples"]
    assert d_star == pytest.approx(
        math.radians(r["crossovers"][1]["phase_margin_deg"]) / (r["crossovers"][1]["w_rad_s"] * 0.01)
    )
    lo, hi = math.floor(d_star), math.ceil(d_star)
    # whole sensor periods of extra delay at the sensor's output = sensor delay + d T
    assert _run_tracking(TRACKING, 20000.0, 0.001, 100.0, 0.01 + lo * 0.01, 20.0) < 1.0
    assert _run_tracking(TRACKING, 20000.0, 0.001, 100.0, 0.01 + hi * 0.01, 20.0) > 1.0


def test_closed_loop_with_delay_matches_the_robot_delay_of_the_sampled_model():
    loop = LOOPS["compliant-msd"]
    for d in (0, 5, 40):
        a = np.max(np.abs(np.linalg.eigvals(sm.closed_loop_with_delay(loop, d))))
        b = np.max(np.abs(np.linalg.eigvals(loop.with_(robot_delay_samples=d).monodromy())))
        assert a == pytest.approx(b, rel=1e-9)
