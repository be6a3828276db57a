"""The DART Sawyer as it is, not as its controller believes (issue 15): the plant apart from the
law's model, each mismatch against its closed form.

Independent references: the numpy URDF chain of ``test_dart_sawyer`` (kinematics, M(q), g(q),
Lambda(q), no DART), hand-computed payload values, a 1-DOF sampled-data model of the 1 kHz
impedance loop with a torque delay, and the reference trajectory recorded on main before the
plant was split from the model (``tests/data/dart_ideal_reference.json``), to rounding.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import dartpy as dart
import numpy as np
import pytest
from scipy.optimize import least_squares
from test_dart_sawyer import UrdfChain

from wpl_mbd.components.dart_log import DartWarnings
from wpl_mbd.components.dart_sawyer import DartSawyer
from wpl_mbd.components.robot_plant import JOINTS, LINKS, PRESET_VALUES
from wpl_mbd.components.sawyer_model import DEFAULT_URDF, load_skeleton
from wpl_mbd.errors import ComponentError, ConfigError

DATA = Path(__file__).resolve().parent / "data"
sys.path.insert(0, str(DATA))
from record_dart_ideal_reference import CASES, trajectory  # noqa: E402

H = 0.001
G = 9.81
REAL = PRESET_VALUES["real"]


@pytest.fixture(scope="module")
def chain():
    return UrdfChain()


def make(**parameters):
    r = DartSawyer("robot", **parameters)
    r.initialize(0.0)
    return r


def hold(r, seconds, **inputs):
    r.set_inputs(inputs)
    for _ in range(round(seconds / H)):
        r.do_step(r.t, H)
    return r.get_outputs()


def position(out):
    return np.array([out["pos_x_m"], out["pos_y_m"], out["pos_z_m"]])


def payload(mass, com_z, ixx=0.0, izz=0.0):
    return {
        "payload_mass_kg": mass,
        "payload_com_z_m": com_z,
        "payload_inertia_xx_kg_m2": ixx,
        "payload_inertia_yy_kg_m2": ixx,
        "payload_inertia_zz_kg_m2": izz,
    }


# -- the ideal preset is the component as it was, to rounding ------------------------------
#: The compiled law (impedance_kernel, issue 10) sums in another order than the numpy law that
#: recorded the reference, so samples differ by rounding only: measured 2.4e-15 (m, m/s, rad)
#: and 5.7e-13 N m over the 400 control steps. The closed loop contracts, so rounding does not
#: grow; a modelling change (one gain, one mass) moves these figures by >= 1e-6.
OUTPUT_ATOL, TORQUE_ATOL_N_M = 1e-12, 1e-10


def _hex_floats(rows):
    return np.array([[float.fromhex(v) for v in rows[k]] for k in sorted(rows, key=int)])


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("extra", [{}, {"plant": "ideal"}], ids=["default", "plant=ideal"])
def test_ideal_preset_reproduces_the_trajectory_recorded_on_main_to_rounding(case, extra):
    reference = json.loads((DATA / "dart_ideal_reference.json").read_text())["cases"][case]
    got = json.loads(json.dumps(trajectory({**CASES[case], **extra})))  # the file's form: keys are strings
    assert sorted(got["outputs"]) == sorted(reference["outputs"])
    np.testing.assert_allclose(_hex_floats(got["outputs"]), _hex_floats(reference["outputs"]), rtol=0, atol=OUTPUT_ATOL)
    np.testing.assert_allclose(
        _hex_floats(got["last_torque"]), _hex_floats(reference["last_torque"]), rtol=0, atol=TORQUE_ATOL_N_M
    )
    np.testing.assert_allclose(
        [float.fromhex(v) for v in got["max_abs_torque"]],
        [float.fromhex(v) for v in reference["max_abs_torque"]],
        rtol=0,
        atol=TORQUE_ATOL_N_M,
    )
    assert got["saturated_steps"] == reference["saturated_steps"] > 0
    # every communication step, not only the kept samples (outputs, then the 7 torques)
    n_out = len(DartSawyer.description.output_names)
    every, every_ref = (np.array([[float.fromhex(v) for v in row] for row in r["rows"]]) for r in (got, reference))
    assert every.shape == every_ref.shape == (220, n_out + 7)
    np.testing.assert_allclose(every[:, :n_out], every_ref[:, :n_out], rtol=0, atol=OUTPUT_ATOL)
    np.testing.assert_allclose(every[:, n_out:], every_ref[:, n_out:], rtol=0, atol=TORQUE_ATOL_N_M)


# -- the plant's masses --------------------------------------------------------------------
def test_real_preset_payload_is_the_ft300_and_the_handle_computed_by_hand():
    # FT 300: 0.3 kg at 17 mm (manual), cylinder r = h = 37.5 mm; handle 0.2 kg, r 15 mm, 100 mm long,
    # centre at 37.5 + 50 = 87.5 mm. Combined centre (0.3 * 0.017 + 0.2 * 0.0875) / 0.5 = 0.0452 m.
    ft_side, ft_axial = 0.3 * (3 * 0.0375**2 + 0.0375**2) / 12, 0.3 * 0.0375**2 / 2
    handle_side, handle_axial = 0.2 * (3 * 0.015**2 + 0.1**2) / 12, 0.2 * 0.015**2 / 2
    side = ft_side + 0.3 * (0.017 - 0.0452) ** 2 + handle_side + 0.2 * (0.0875 - 0.0452) ** 2
    assert REAL["payload_mass_kg"] == pytest.approx(0.5, abs=1e-15)
    assert [REAL[f"payload_com_{a}_m"] for a in "xyz"] == pytest.approx([0.0, 0.0, 0.0452], abs=1e-15)
    assert REAL["payload_inertia_xx_kg_m2"] == pytest.approx(side, rel=1e-12)
    assert REAL["payload_inertia_yy_kg_m2"] == pytest.approx(side, rel=1e-12)
    assert REAL["payload_inertia_zz_kg_m2"] == pytest.approx(ft_axial + handle_axial, rel=1e-12)
    assert [REAL[f"payload_inertia_{k}_kg_m2"] for k in ("xy", "xz", "yz")] == [0.0, 0.0, 0.0]


def test_plant_masses_are_the_model_with_the_scale_errors_and_the_payload():
    """M(q) and g(q) of the simulated arm against the numpy chain with the same changes."""
    chain = UrdfChain()
    scales = {f"mass_scale_{link}": 1.0 + 0.05 * (i + 1) for i, link in enumerate(LINKS)}
    scales.update({f"inertia_scale_{link}": 1.5 - 0.05 * i for i, link in enumerate(LINKS)})
    r = make(**scales, **payload(0.5, 0.0452, 9.15e-4, 2.33e-4), payload_com_x_m=0.01)
    for i, link in enumerate(LINKS):
        chain.links[link] = dict(
            chain.links[link],
            mass=chain.links[link]["mass"] * (1.0 + 0.05 * (i + 1)),
            inertia=chain.links[link]["inertia"] * (1.5 - 0.05 * i),
        )
    chain.links["right_hand"] = dict(
        mass=0.5 + 1e-8, com=np.array([0.01, 0.0, 0.0452]), rot=np.eye(3), inertia=np.diag([9.15e-4, 9.15e-4, 2.33e-4])
    )
    q = r.q
    np.testing.assert_allclose(r.mass_matrix(), chain.mass_matrix(q), rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.gravity(), chain.gravity(q), rtol=0, atol=1e-6)
    # the law's model (queries at a given q) is the URDF as it is
    plain = UrdfChain()
    np.testing.assert_allclose(r.mass_matrix(q), plain.mass_matrix(q), rtol=0, atol=1e-7)
    np.testing.assert_allclose(r.gravity(q), plain.gravity(q), rtol=0, atol=1e-6)


# -- payload: static sag m g / K_z, shared with a human who holds the plane ---------------
@pytest.mark.parametrize("mode, kz", [("compliant", 5000.0), ("tracking", 2000.0)])
def test_unmodelled_payload_sags_the_hand_by_mg_over_kz(mode, kz):
    m = REAL["payload_mass_kg"]
    r = make(
        mode=mode,
        stiffness_xy_N_per_m=500.0,
        damping_xy_N_s_per_m=60.0,
        stiffness_z_N_per_m=kz,
        **payload(m, 0.0452, 9.15e-4, 2.33e-4),
    )
    pos = position(hold(r, 1.5, ref_pos_x_m=0.0, ref_pos_y_m=0.5, ref_pos_z_m=0.0)) - [0.0, 0.5, 0.0]
    sag = m * G / kz  # 0.98 mm at K_z = 5000 N/m
    assert pos[2] == pytest.approx(-sag, rel=0.01)
    assert np.abs(pos[:2]).max() < 0.02 * sag  # COM below the hand on the tool axis: no moment


@pytest.mark.parametrize("k_human", [200.0, 5000.0])
def test_payload_weight_is_shared_between_the_plane_constraint_and_the_human(k_human):
    """A hand that holds the plane z = 0 with stiffness k_h (the experiment's arm: 200 N/m) and the
    plane constraint K_z = 5000 N/m carry m g in proportion: z = -m g / (K_z + k_h), force on the
    human k_h m g / (K_z + k_h) downward. The loop is closed here every 1 ms, as the master does."""
    m, kz, d_human = REAL["payload_mass_kg"], 5000.0, 30.0
    r = make(mode="compliant", stiffness_xy_N_per_m=500.0, damping_xy_N_s_per_m=60.0, **payload(m, 0.0452))
    r.set_inputs({"ref_pos_x_m": 0.0, "ref_pos_y_m": 0.5, "ref_pos_z_m": 0.0})
    for _ in range(1500):
        out = r.get_outputs()
        r.set_inputs({"ext_force_z_N": -k_human * out["pos_z_m"] - d_human * out["vel_z_m_per_s"]})
        r.do_step(r.t, H)
    z = r.get_outputs()["pos_z_m"]
    on_human = k_human * z  # the hand pushes the human's hand down by k_h |z|
    assert z == pytest.approx(-m * G / (kz + k_human), rel=0.01)
    assert on_human == pytest.approx(-k_human * m * G / (kz + k_human), rel=0.01)


# -- Coulomb friction: a force dead band ---------------------------------------------------
COULOMB = {f"friction_coulomb_{j}_N_m": REAL[f"friction_coulomb_{j}_N_m"] for j in JOINTS}
V_EPS = 1e-4  # rad/s: a sharp smooth-Coulomb model for the dead band


def breakaway(chain, q, u):
    """F_break(u): the smallest push along unit u that a joint's Coulomb friction cannot hold.

    At rest the law adds nothing (K_p = 0, no error), so joint i holds while |J_v,i . F| <= tau_c,i:
    the hand is held iff max_i |J_v,i . F| / tau_c,i <= 1 (an infinity norm of J_v^T F weighted by
    1 / tau_c), so F_break(u) = 1 / max_i (|J_v,i . u| / tau_c,i). Also returns the ratios r_i."""
    jv = chain.point_jacobian(q, "right_hand", np.zeros(3))[0]
    tau_c = np.array(list(COULOMB.values()))
    ratios = np.abs(jv.T @ u) / tau_c
    return 1.0 / ratios.max(), ratios


@pytest.mark.parametrize("angle_deg", [0, 45, 90, 135])
def test_coulomb_friction_holds_the_hand_below_the_breakaway_force(chain, angle_deg):
    """Below F_break every joint creeps at v_eps atanh(|J_v,i . F| / tau_c,i) (the smooth model in
    balance with the push) and the hand stays put; without friction it would move at F / K_v."""
    u = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg)), 0.0])
    kv = 60.0
    r = make(
        mode="compliant",
        stiffness_xy_N_per_m=0.0,
        damping_xy_N_s_per_m=kv,
        friction_velocity_scale_rad_per_s=V_EPS,
        **COULOMB,
    )
    f_break, ratios = breakaway(chain, r.q, u)
    force = 0.8 * f_break * u
    r.set_inputs(
        {
            "ref_pos_x_m": 0.0,
            "ref_pos_y_m": 0.5,
            "ref_pos_z_m": 0.0,
            "ext_force_x_N": force[0],
            "ext_force_y_N": force[1],
        }
    )
    peak = np.zeros(7)
    for _ in range(1000):
        r.do_step(r.t, H)
        peak = np.maximum(peak, np.abs(r.dq))
    moved = (position(r.get_outputs()) - [0.0, 0.5, 0.0]) @ u
    np.testing.assert_allclose(peak, V_EPS * np.arctanh(0.8 * f_break * ratios), rtol=0.1, atol=0.05 * V_EPS)
    assert abs(moved) < 0.01 * (0.8 * f_break / kv) * 1.0  # < 1 % of the frictionless travel in 1 s


@pytest.mark.parametrize("angle_deg", [0, 45, 135])
def test_above_the_breakaway_force_the_predicted_joint_slips_first(chain, angle_deg):
    u = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg)), 0.0])
    r = make(
        mode="compliant",
        stiffness_xy_N_per_m=0.0,
        damping_xy_N_s_per_m=60.0,
        friction_velocity_scale_rad_per_s=V_EPS,
        **COULOMB,
    )
    f_break, ratios = breakaway(chain, r.q, u)
    slipping = np.flatnonzero(1.1 * f_break * ratios > 1.0)
    assert slipping.tolist() == [int(np.argmax(ratios))]  # one joint beyond its friction at 1.1 F_break
    force = 1.1 * f_break * u
    r.set_inputs(
        {
            "ref_pos_x_m": 0.0,
            "ref_pos_y_m": 0.5,
            "ref_pos_z_m": 0.0,
            "ext_force_x_N": force[0],
            "ext_force_y_N": force[1],
        }
    )
    first = None
    for _ in range(1000):
        r.do_step(r.t, H)
        fast = np.flatnonzero(np.abs(r.dq) > 3 * V_EPS)  # a held joint creeps at most atanh(0.95) v_eps = 1.8 v_eps
        if fast.size:
            first = fast.tolist()
            break
    assert first == slipping.tolist()


def test_real_preset_dead_band_in_x_and_y_at_the_start_of_the_experiment(chain):
    """The figures docs/components.md quotes: F_break along x and y at the paper path's start."""
    r = DartSawyer("robot", plant="real")
    fx, _ = breakaway(chain, r.q_start, np.array([1.0, 0.0, 0.0]))
    fy, _ = breakaway(chain, r.q_start, np.array([0.0, 1.0, 0.0]))
    assert (round(fx, 2), round(fy, 2)) == (1.35, 1.11)


def test_smooth_friction_is_integrated_implicitly_and_only_dissipates(chain):
    """The friction torque DART applied, recovered from the motion (M dv / h + c + g - J^T F - tau),
    is -d(v) v' with the secant d(v) = tau_c tanh(v / v_eps) / v + b of the old velocity v at the
    new velocity v'; so it never pushes a joint along (tau_f v' <= 0), and it differs from the
    smooth model -tau_c tanh(v' / v_eps) - b v' by at most tau_c |v' - v| / v_eps (exact when the
    velocity is steady)."""
    coulomb = np.array([1.0, 1.0, 0.5, 0.5, 0.15, 0.15, 0.15])
    viscous = np.array([0.5, 0.5, 0.25, 0.25, 0.05, 0.05, 0.05])
    v_eps = 0.01
    params = {f"friction_coulomb_{j}_N_m": c for j, c in zip(JOINTS, coulomb)}
    params.update({f"friction_viscous_{j}_N_m_s_per_rad": b for j, b in zip(JOINTS, viscous)})
    r = make(mode="compliant", stiffness_xy_N_per_m=300.0, damping_xy_N_s_per_m=40.0, **params)
    force = np.array([0.0, -6.0, 0.0])
    r.set_inputs({"ref_pos_x_m": 0.0, "ref_pos_y_m": 0.5, "ref_pos_z_m": 0.0, "ext_force_y_N": force[1]})
    checked, steady = 0, 0
    for k in range(600):
        q, dq = r.q, r.dq
        r.do_step(r.t, H)
        if k % 6:
            continue
        jv = chain.point_jacobian(q, "right_hand", np.zeros(3))[0]
        recovered = (
            chain.mass_matrix(q) @ (r.dq - dq) / H + r.coriolis(q, dq) + chain.gravity(q) - jv.T @ force - r.last_torque
        )
        x = dq / v_eps
        secant = np.where(np.abs(x) > 1e-12, coulomb * np.tanh(x) / np.where(x == 0, 1, x) / v_eps, coulomb / v_eps)
        np.testing.assert_allclose(recovered, -(secant + viscous) * r.dq, rtol=0, atol=2e-5)
        assert np.all(recovered * r.dq <= 1e-9)
        # |tau_c (tanh(x') - tanh(x) x' / x)| <= tau_c |x' - x|: the slope of the difference lies in (-1, 1)
        model = -coulomb * np.tanh(r.dq / v_eps) - viscous * r.dq
        assert np.all(np.abs(recovered - model) <= coulomb * np.abs(r.dq - dq) / v_eps + 2e-5)
        steady += int(np.sum(np.abs(r.dq - dq) < v_eps / 100))
        checked += 1
    assert checked == 100 and steady > 100 and np.abs(r.dq).max() > 0.005  # it moved, and mostly calmly


# -- delay: the sampled-data loop's damping -------------------------------------------------
def sampled_data_loop(lam, kp, kv, d, h=H):
    """1-DOF model of the 1 kHz impedance loop with the force command d periods late.

    State z_k = [x_k, v_k, u_{k-1}, ..., u_{k-d}]; the law u_k = -K_p x_k - K_v v_k, applied at
    step k + d; DART's semi-implicit Euler v_{k+1} = v_k + h u_{k-d} / Lambda, x_{k+1} = x_k + h v_{k+1}.
    Returns the closed-loop matrix and the dominant (slowest-decaying) oscillatory pair as
    (sigma, omega_d, zeta) of s = ln(z) / h. (i8-analysis builds a general sampled-data analysis
    in wpl_mbd/analysis/; this small model can be replaced by theirs.)"""
    n = 2 + d
    law = np.zeros(n)
    law[:2] = -kp, -kv
    applied = law if d == 0 else np.eye(n)[1 + d]
    a = np.zeros((n, n))
    a[1] = np.eye(n)[1] + h / lam * applied
    a[0] = np.eye(n)[0] + h * a[1]
    if d:
        a[2] = law
        a[3:, 2:-1] = np.eye(d - 1)
    s = np.log(np.linalg.eigvals(a).astype(complex)) / h
    s = s[np.abs(s.imag) > 1e-9]
    dominant = s[np.argmax(s.real)]
    return a, (-dominant.real, abs(dominant.imag), -dominant.real / abs(dominant))


def test_sampled_data_model_without_delay_tends_to_the_continuous_loop():
    _, (sigma, wd, zeta) = sampled_data_loop(0.4, 2000.0, 20.0, 0, h=1e-6)
    wn = math.sqrt(2000.0 / 0.4)
    assert zeta == pytest.approx(20.0 / (2 * math.sqrt(2000.0 * 0.4)), rel=1e-3)
    assert wd == pytest.approx(wn * math.sqrt(1 - zeta**2), rel=1e-3)


@pytest.mark.parametrize("d", [0, 3, 6])
def test_torque_delay_moves_the_damping_as_the_sampled_data_model_predicts(chain, d):
    """A 5 mm reference step in y (K_p = 2000 N/m, K_v = 20 N s/m): the damped sinusoid fitted to
    DART's response against the dominant pair of the model with Lambda_yy of the pose; with d = 0,
    3, 6 periods the predicted zeta falls 0.35 -> 0.25 -> 0.11. Tolerances: zeta 0.01 absolute,
    decay rate 6 %, damped frequency 1 %, the whole response within 1.5 % of the step."""
    kp, kv, x0, y0, step = 2000.0, 20.0, -0.22, 0.44, 0.005
    r = make(stiffness_xy_N_per_m=kp, damping_xy_N_s_per_m=kv, start_x_m=x0, start_y_m=y0, torque_delay_periods=d)
    lam = chain.task_mass_matrix(r.q)[1, 1]
    a, (sigma, wd, zeta) = sampled_data_loop(lam, kp, kv, d)
    r.set_inputs({"ref_pos_x_m": x0, "ref_pos_y_m": y0 + step, "ref_pos_z_m": 0.0})
    y = []
    for _ in range(800):
        r.do_step(r.t, H)
        y.append(r.get_outputs()["pos_y_m"] - y0)
    y, t = np.array(y), H * np.arange(1, 801)
    state, model = np.zeros(2 + d), []  # the model's own step response: x - step from -step
    state[0] = -step
    for _ in range(800):
        state = a @ state
        model.append(state[0] + step)
    fit = least_squares(
        lambda p: p[0] + np.exp(-p[3] * t) * (p[1] * np.cos(p[4] * t) + p[2] * np.sin(p[4] * t)) - y,
        [step, -step, 0.0, sigma, wd],
    )
    fit_sigma, fit_wd = fit.x[3], fit.x[4]
    assert fit_sigma / math.hypot(fit_sigma, fit_wd) == pytest.approx(zeta, abs=0.01)
    assert fit_sigma == pytest.approx(sigma, rel=0.06)
    assert fit_wd == pytest.approx(wd, rel=0.01)
    assert np.abs(np.array(model) - y).max() < 0.015 * step
    if d == 6:
        assert zeta < 0.12  # a third of the undelayed damping


def test_delay_applies_each_command_d_periods_later():
    r = make(mode="compliant", stiffness_xy_N_per_m=500.0, damping_xy_N_s_per_m=60.0, torque_delay_periods=3)
    hold_torque = r.last_torque.copy()
    r.set_inputs({"ref_pos_x_m": 0.0, "ref_pos_y_m": 0.52, "ref_pos_z_m": 0.0})
    commands, applied = [], []
    for _ in range(20):
        r.do_step(r.t, H)
        commands.append(r.last_command.copy())
        applied.append(r.last_torque.copy())
    for k in range(3):
        assert applied[k].tolist() == hold_torque.tolist()  # the hold torque before the first command
    for k in range(3, 20):
        assert applied[k].tolist() == commands[k - 3].tolist()


# -- torque noise -------------------------------------------------------------------------
def test_torque_noise_is_seeded_white_and_of_the_given_sigma():
    sigma = np.array([0.2, 0.2, 0.1, 0.1, 0.05, 0.05, 0.05])
    params = {f"torque_noise_sigma_{j}_N_m": s for j, s in zip(JOINTS, sigma)}
    runs = []
    for seed in (3, 3, 4):
        r = make(
            mode="compliant", stiffness_xy_N_per_m=500.0, damping_xy_N_s_per_m=60.0, torque_noise_seed=seed, **params
        )
        r.set_inputs({"ref_pos_x_m": 0.0, "ref_pos_y_m": 0.5, "ref_pos_z_m": 0.0})
        noise = []
        for _ in range(2000):
            r.do_step(r.t, H)
            noise.append(r.last_torque - r.last_command)
        runs.append((np.array(noise), r.q))
    noise, q = runs[0]
    n = len(noise)
    assert np.all(np.abs(noise.mean(axis=0)) < 4 * sigma / math.sqrt(n))
    np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.05)
    lag1 = [np.corrcoef(noise[:-1, i], noise[1:, i])[0, 1] for i in range(7)]
    assert np.all(np.abs(lag1) < 4 / math.sqrt(n))
    assert runs[1][0].tolist() == noise.tolist() and runs[1][1].tolist() == q.tolist()  # same seed
    assert not np.allclose(runs[2][0], noise)  # another seed


# -- parameters, system files, studies ----------------------------------------------------
@pytest.mark.parametrize(
    "key, value, message",
    [
        ("plant", "realistic", "plant = 'realistic': must be one of ideal, real"),
        (
            "friction_coulomb_right_j2_N_m",
            -0.5,
            "friction_coulomb_right_j2_N_m = -0.5: must be a number in [0, 40] N.m",
        ),
        ("torque_delay_periods", 1.5, "torque_delay_periods = 1.5: must be an integer in [0, 100]"),
        ("torque_delay_periods", True, "torque_delay_periods = True: must be an integer in [0, 100]"),
        ("mass_scale_right_l3", float("nan"), "mass_scale_right_l3 = nan: must be a number in [0.5, 2] 1"),
        (
            "payload_inertia_zz_kg_m2",
            0.5,
            "payload_inertia_*_kg_m2 = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.5]]: must be a physical inertia",
        ),
    ],
)
def test_bad_plant_parameter_names_the_parameter_value_and_range(key, value, message):
    with pytest.raises(ConfigError) as info:
        DartSawyer("robot", **{key: value})
    assert str(info.value).startswith(f"component 'robot': {message}")


def test_real_preset_values_can_be_overridden_one_by_one():
    r = DartSawyer("robot", plant="real", friction_coulomb_right_j0_N_m=2.0, torque_delay_periods=0)
    assert r.plant.coulomb_N_m.tolist() == [2.0, 1.0, 0.5, 0.5, 0.15, 0.15, 0.15]
    assert r.plant.delay_periods == 0 and r.plant.payload_mass_kg == pytest.approx(0.5)
    assert r.parameters["plant"] == "real" and r.parameters["friction_coulomb_right_j0_N_m"] == 2.0
    names = [p.name for p in DartSawyer.description.parameters]
    assert {
        "plant",
        "payload_mass_kg",
        "friction_viscous_right_j6_N_m_s_per_rad",
        "inertia_scale_right_l0",
        "torque_noise_seed",
    } <= set(names)


def test_real_robot_system_file_builds_and_its_plant_parameters_take_study_overrides():
    from wpl_mbd.assembly import load_system

    root = Path(__file__).resolve().parents[1]
    built = load_system(root / "models" / "systems" / "paper-experiment-real-robot.toml")
    robot = built.system.components["robot"]
    assert robot.parameters["plant"] == "real" and not robot.plant.ideal
    assert robot.plant.payload_mass_kg == pytest.approx(0.5) and robot.plant.delay_periods == 1
    built = load_system(
        root / "models" / "systems" / "paper-experiment-real-robot.toml",
        overrides={"robot.friction_coulomb_right_j1_N_m": 3.0, "robot.torque_delay_periods": 2},
    )
    robot = built.system.components["robot"]
    assert robot.plant.coulomb_N_m[1] == 3.0 and robot.plant.delay_periods == 2
    with pytest.raises(ConfigError, match="components.robot.parameters.torque_delay_periods = -1"):
        load_system(
            root / "models" / "systems" / "paper-experiment-real-robot.toml",
            overrides={"robot.torque_delay_periods": -1},
        )
    ideal = load_system(root / "models" / "systems" / "paper-experiment.toml").system.components["robot"]
    assert ideal.parameters["plant"] == "ideal" and ideal.plant.ideal


# -- DART's warnings: counted, not streamed -------------------------------------------------
def test_dart_warnings_are_counted_and_other_text_is_passed_on(capfd):
    world = dart.simulation.World()
    world.setTimeStep(H)
    skel = load_skeleton(DEFAULT_URDF)
    world.addSkeleton(skel)
    warnings = DartWarnings()
    for _ in range(5):
        with warnings.capture():
            skel.setForces(np.full(7, np.nan))
            world.step()
    with warnings.capture():
        os.write(2, b"not from DART\n")
    err = capfd.readouterr().err
    assert "Warning [" not in err and err == "not from DART\n"
    assert warnings.total > 0 and all("right_j" in message for message in warnings.counts)
    assert all(n % 5 == 0 for n in warnings.counts.values())  # the same messages in every step
    assert warnings.summary().startswith(f"DART printed {warnings.total} warnings ({len(warnings.counts)} kinds): ")
    warnings.close()


def test_a_nan_force_into_dart_is_an_error_naming_the_input_not_a_stream_of_warnings(capfd):
    r = make(mode="compliant", stiffness_xy_N_per_m=500.0, damping_xy_N_s_per_m=60.0)
    r.set_inputs({"ref_pos_x_m": 0.0, "ref_pos_y_m": 0.5, "ref_pos_z_m": 0.0, "ext_force_y_N": float("nan")})
    with pytest.raises(
        ComponentError,
        match=r"component 'robot' at t = 0 s: .*not finite.*non-finite "
        r"inputs: ext_force_y_N = nan",
    ):
        r.do_step(0.0, 0.01)
    r.terminate()
    err = capfd.readouterr().err
    assert "Warning [" not in err
    if r.dart_warnings.total:  # one summary line, no stream
        assert err.startswith(f"component 'robot': DART printed {r.dart_warnings.total} warning")
        assert err.count("\n") == 1
    else:
        assert err == ""


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_a_nan_measured_force_in_tracking_mode_stops_at_the_law():
    r = make(mode="tracking")
    r.set_inputs({"ref_pos_x_m": 0.0, "ref_pos_y_m": 0.5, "ref_pos_z_m": 0.0, "meas_force_x_N": float("inf")})
    with pytest.raises(
        ComponentError,
        match=r"control law torque is not finite .*non-finite inputs: "
        r"meas_force_x_N = inf",
    ):
        r.do_step(0.0, H)
