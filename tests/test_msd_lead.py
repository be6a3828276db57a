"""progression_mode 2 (lead) of msd_human / msd_human_delayed: the human leads at its own speed.

In a led iteration the voluntary point X_v is a minimum-jerk traversal of the desired path in x
with T = L / lead_speed_m_per_s (L: arc length of the path), so its mean speed along the path is
lead_speed_m_per_s; in the other iterations (lead_scope 0: all but the first) the human follows
the robot's x exactly as progression_mode 1 does. The expected values below are computed here:
L by scipy's adaptive quadrature, the hand by scipy's ODE solver on
    m dv_a/dt = K (X_v - x_a) + D (V_v - v_a)      (contact K_c = D_c = 0: the robot offers no resistance).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from wpl_mbd.components.fmu import FmuComponent
from wpl_mbd.errors import ComponentError

# default parameters of the msd humans (modelDescription.xml start values)
M, K, D = 1.5, 200.0, 20.0
A, OMEGA, PHASE, OFFSET, X0, X1 = 0.2, 10 * math.pi / 3, 4 * math.pi / 3, 0.44, -0.7, -0.1
SPEED = 0.2  # m/s: a short traversal for the test
FREE = {
    "progression_mode": 2,
    "lead_speed_m_per_s": SPEED,
    "period_spread": 0.0,
    "contact_stiffness_N_per_m": 0.0,
    "contact_damping_N_s_per_m": 0.0,
}
NAMES = ["voluntary_x_m", "voluntary_y_m", "hand_x_m", "hand_y_m", "iteration_period_s", "iteration_start_s"]


def y_d(s):
    return OFFSET + A * math.sin(OMEGA * s + PHASE)


def dy_d(s):
    return A * OMEGA * math.cos(OMEGA * s + PHASE)


def arc_length():
    return quad(lambda s: math.sqrt(1.0 + dy_d(s) ** 2), X0, X1, limit=200, epsabs=1e-13)[0]


def min_jerk(t, T):
    """x_v(t), dx_v/dt of the minimum-jerk traversal from X0 to X1 in T (Flash & Hogan 1985)."""
    tau = min(max(t / T, 0.0), 1.0)
    return (X0 + (X1 - X0) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5), (X1 - X0) * 30 * tau**2 * (1 - tau) ** 2 / T)


def still(x, y):
    return lambda t: {
        "pos_x_m": x,
        "pos_y_m": y,
        "pos_z_m": 0.0,
        "vel_x_m_per_s": 0.0,
        "vel_y_m_per_s": 0.0,
        "vel_z_m_per_s": 0.0,
    }


def run(fmu, params, inputs_at, t_end, h, iteration_at=lambda t: 1.0):
    """Rows [t, NAMES...] at t = i h, inputs (and the iteration input) set before reading."""
    c = FmuComponent("human", fmu, params)
    c.set_inputs({**inputs_at(0.0), "iteration": iteration_at(0.0), "learning": 1.0})
    c.initialize(0.0)
    rows = []
    try:
        for i in range(int(round(t_end / h)) + 1):
            t = i * h
            c.set_inputs({**inputs_at(t), "iteration": iteration_at(t), "learning": 1.0})
            v = {**c.get_outputs(), **c.get_variables(NAMES)}
            rows.append([t] + [v[n] for n in NAMES] + [v["force_x_N"], v["force_y_N"]])
            c.do_step(t, h)
    finally:
        c.terminate()
    return np.array(rows)


@pytest.mark.parametrize("name", ["msd_human", "msd_human_delayed"])
def test_lead_mode_moves_the_hand_at_its_set_speed_when_the_robot_offers_no_resistance(name):
    L = arc_length()
    T = L / SPEED
    h = 0.01
    rows = run(name, FREE, still(X0, y_d(X0)), T + 2.0, h)
    t, xv, yv, xa, ya, period = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4], rows[:, 5]
    assert period == pytest.approx(T, rel=1e-9)  # T = L / speed with L by quadrature
    assert not rows[:, 7:9].any()  # no contact: no force on the robot
    # the voluntary point: minimum-jerk in x on the path; its mean speed along the path is the set speed
    expected = np.array([min_jerk(ti, T)[0] for ti in t])
    assert np.allclose(xv, expected, atol=1e-12, rtol=0) and np.allclose(yv, [y_d(s) for s in expected], atol=1e-12)
    inside = t <= T
    travelled = np.sum(np.hypot(np.diff(xv[inside]), np.diff(yv[inside])))
    last = t[inside][-1]  # the last sample at or before T (the traversal is at rest there: v ~ (T - t)^2)
    assert travelled / last == pytest.approx(SPEED, rel=2e-3)

    # the hand: the arm's mass-spring-damper driven by X_v, integrated here by scipy
    def rhs(ti, s):
        x, y, vx, vy = s
        xd, vxd = min_jerk(ti, T)
        return [vx, vy, (K * (xd - x) + D * (vxd - vx)) / M, (K * (y_d(xd) - y) + D * (dy_d(xd) * vxd - vy)) / M]

    sol = solve_ivp(rhs, (0.0, t[-1]), [X0, y_d(X0), 0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-12, max_step=0.005)
    assert np.allclose(xa, sol.y[0], atol=2e-6) and np.allclose(ya, sol.y[1], atol=2e-6)
    # the hand itself covers the path in about T: at the mean set speed
    hand_travelled = np.sum(np.hypot(np.diff(xa[inside]), np.diff(ya[inside])))
    assert hand_travelled / last == pytest.approx(SPEED, rel=0.03)
    assert xa[-1] == pytest.approx(X1, abs=1e-4) and ya[-1] == pytest.approx(y_d(X1), abs=1e-4)


def test_default_lead_speed_gives_table_ii_first_period_on_the_experiment_path():
    """Paper Section V path y = 0.18 sin(pi x / 0.28) + 0.5 on [0, 0.56]: T1 = L / 0.02909 = 32.49 s."""
    amp, omega = 0.18, math.pi / 0.28
    L = quad(lambda s: math.sqrt(1.0 + (amp * omega * math.cos(omega * s)) ** 2), 0.0, 0.56, limit=200)[0]
    path = {
        "path_amplitude_m": amp,
        "path_omega_rad_per_m": omega,
        "path_phase_rad": 0.0,
        "path_offset_m": 0.5,
        "path_x_start_m": 0.0,
        "path_x_end_m": 0.56,
        "plane_z_m": 0.0,
    }
    c = FmuComponent("human", "msd_human", {"progression_mode": 2, "period_spread": 0.0, **path})
    c.initialize(0.0)
    period = c.get_variables(["iteration_period_s", "lead_speed_m_per_s"])
    c.terminate()
    assert period["iteration_period_s"] == pytest.approx(L / period["lead_speed_m_per_s"], rel=1e-9)
    assert round(period["iteration_period_s"], 2) == 32.49


def test_lead_mode_on_a_path_of_no_length_is_an_error():
    c = FmuComponent("human", "msd_human", {"progression_mode": 2, "path_x_end_m": X0})
    with pytest.raises(ComponentError, match=r"progression_mode = 2 \(lead\) needs a desired path of length > 0"):
        c.initialize(0.0)
    c.terminate()


@pytest.mark.parametrize("name", ["msd_human", "msd_human_delayed"])
def test_after_the_led_iteration_the_human_is_the_follower_bit_for_bit(name):
    """lead_scope 0: from the second iteration's restart (re-grip: x_a = X, v_a = V) the outputs equal
    those of progression_mode 1 exactly, for the same robot motion."""

    def robot(t):
        s = X0 + 0.1 * t
        return {
            "pos_x_m": s,
            "pos_y_m": y_d(s) + 0.01 * math.sin(5 * t),
            "pos_z_m": 0.0,
            "vel_x_m_per_s": 0.1,
            "vel_y_m_per_s": dy_d(s) * 0.1 + 0.05 * math.cos(5 * t),
            "vel_z_m_per_s": 0.0,
        }

    def iteration(t):
        return 1.0 if t < 1.0 else 2.0

    lead = run(name, {"progression_mode": 2, "lead_scope": 0}, robot, 3.0, 0.01, iteration)
    follow = run(name, {"progression_mode": 1}, robot, 3.0, 0.01, iteration)
    t = lead[:, 0]
    assert lead[t < 1.0, 5].min() > 0 and not follow[:, 5].any()  # led: a period; following: none
    after = t > 1.0 + 1e-9  # the restart happens in the step from t = 1.0
    assert after.sum() > 100
    assert np.array_equal(lead[after, 1:].view(np.uint64), follow[after, 1:].view(np.uint64))


def test_lead_scope_every_leads_each_iteration_with_its_own_draw():
    """lead_scope 1: each iteration restarts the traversal, T_k = (L / speed)(1 + spread u_k)."""
    spread = 0.2
    params = {"progression_mode": 2, "lead_scope": 1, "lead_speed_m_per_s": SPEED, "period_spread": spread, "seed": 5}
    rows = run("msd_human", params, still(X0, y_d(X0)), 2.0, 0.01, lambda t: 1.0 if t < 1.0 else 2.0)
    t, xv, period, start = rows[:, 0], rows[:, 1], rows[:, 5], rows[:, 6]
    first, second = period[t < 1.0][-1], period[-1]
    T = arc_length() / SPEED
    for p in (first, second):  # each within the spread around L / speed
        assert T * (1 - spread) <= p < T * (1 + spread)
    assert first != second and start[-1] == pytest.approx(1.0)
    assert xv[-1] == pytest.approx(min_jerk(t[-1] - 1.0, second)[0], abs=1e-12)  # the second traversal from P_0
