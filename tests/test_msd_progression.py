"""progression_mode of msd_human / msd_human_delayed: 0 = time (minimum-jerk in time), 1 = follow.

In follow mode the voluntary point is the desired path point at the robot's x,
X_v = (c, y_d(c), plane_z), c = clamp(X_x, x_start, x_end), V_v = (V_x, y_d'(c) V_x, 0) inside the
path's x range and 0 where clamped. The checks below are closed forms of the hand's linear
mass-spring-damper (fmus/common/msd_core.h):
    m dv_a/dt = K (X_v - x_a) + D (V_v - v_a) - F,   F = K_c (x_a - X) + D_c (v_a - V).
"""

from __future__ import annotations

import io
import math
import subprocess
import tarfile
from pathlib import Path

import numpy as np
import pytest

from wpl_mbd.components.fmu import FmuComponent, describe_fmu
from wpl_mbd.errors import ComponentError
from wpl_mbd.fmu_build import ensure_fmu

REPO = Path(__file__).resolve().parents[1]
#: last commit before progression_mode: its msd sources are the reference of the time mode
REFERENCE_COMMIT = "5c959819aab5356c401158a63da69ed2fc3db7fb"

# default parameters of the msd humans (modelDescription.xml start values)
M, K, D, KC, DC = 1.5, 200.0, 20.0, 2000.0, 50.0
A, OMEGA, PHASE, OFFSET, X0, X1, Z = 0.2, 10 * math.pi / 3, 4 * math.pi / 3, 0.44, -0.7, -0.1, 0.0
K_SERIES = K * KC / (K + KC)  # arm and contact springs in series
FORCES = ["force_x_N", "force_y_N", "force_z_N"]
LOCALS = [
    "voluntary_x_m",
    "voluntary_y_m",
    "voluntary_z_m",
    "hand_x_m",
    "hand_y_m",
    "hand_z_m",
    "iteration_period_s",
    "iteration_start_s",
]
FOLLOW = {"progression_mode": 1}


def y_d(s):
    return OFFSET + A * math.sin(OMEGA * s + PHASE)


def dy_d(s):
    return A * OMEGA * math.cos(OMEGA * s + PHASE)


def still(x, y, z=Z):
    return lambda t: {
        "pos_x_m": x,
        "pos_y_m": y,
        "pos_z_m": z,
        "vel_x_m_per_s": 0.0,
        "vel_y_m_per_s": 0.0,
        "vel_z_m_per_s": 0.0,
    }


def on_path(x_start, speed):
    """Robot moving along the desired path at constant x speed: X = (s, y_d(s), plane_z), s = x_start + speed t."""

    def robot(t):
        s = x_start + speed * t
        return {
            "pos_x_m": s,
            "pos_y_m": y_d(s),
            "pos_z_m": Z,
            "vel_x_m_per_s": speed,
            "vel_y_m_per_s": dy_d(s) * speed,
            "vel_z_m_per_s": 0.0,
        }

    return robot


def run(fmu, params, inputs_at, t_end, h, names=FORCES, t0=0.0):
    """Rows [t, names...] at every communication point t0 + i h; inputs_at(t) is set before reading."""
    c = FmuComponent("human", fmu, params)
    c.set_inputs(inputs_at(t0))
    c.initialize(t0)
    n = int(round((t_end - t0) / h))
    rows = []
    try:
        for i in range(n + 1):
            t = t0 + i * h
            c.set_inputs(inputs_at(t))
            values = {**c.get_outputs(), **c.get_variables([x for x in names if x not in FORCES])}
            rows.append([t] + [values[x] for x in names])
            if i < n:
                c.do_step(t, h)
    finally:
        c.terminate()
    return np.array(rows)


# ----------------------------------------------------------------------------- declaration


@pytest.mark.parametrize("name", ["msd_human", "msd_human_delayed"])
def test_progression_mode_is_a_fixed_integer_parameter_defaulting_to_time(name):
    from fmpy import read_model_description

    md = read_model_description(str(ensure_fmu(name)), validate=True)
    v = {x.name: x for x in md.modelVariables}["progression_mode"]
    assert (v.type, v.causality, v.variability, v.initial, v.start) == ("Integer", "parameter", "fixed", "exact", "0")
    assert v.valueReference == 1 and "follow" in v.description and "time" in v.description
    c = FmuComponent("human", name)
    c.initialize(0.0)
    assert c.get_variables(["progression_mode", "seed"]) == {"progression_mode": 0.0, "seed": 0.0}
    c.terminate()


@pytest.mark.parametrize("mode", [-1, 3])
def test_unknown_progression_mode_is_an_error(mode):
    c = FmuComponent("human", "msd_human", {"progression_mode": mode})
    with pytest.raises(ComponentError, match=rf"progression_mode = {mode} is outside its declared range \[0, 2\]"):
        c.initialize(0.0)
    c.terminate()


@pytest.mark.parametrize("name", ["msd_human", "msd_human_delayed"])
def test_feedthrough_stays_per_axis_in_follow_mode(name):
    """In follow mode X_v depends on pos_x, vel_x, but X_v only drives the hand state (integrated in
    fmi2DoStep); the force at a communication point is K_c (x_a - X) + D_c (v_a - V) of the state and
    the current inputs of the same axis (also in msd_human_delayed: the contact is not delayed). So
    the declared direct feedthrough is pos_a, vel_a -> force_a for both, and pos_x acts on force_y
    from the next communication point on (msd_human) or once the reaction delay has passed
    (msd_human_delayed: X_v stays at the perceived, old x)."""
    per_axis = {(f"{q}_{a}_{u}", f"force_{a}_N") for a in "xyz" for q, u in (("pos", "m"), ("vel", "m_per_s"))}
    assert describe_fmu(ensure_fmu(name)).feedthrough == per_axis
    delayed = name == "msd_human_delayed"
    x, h = -0.45, 1e-3
    c = FmuComponent("human", name, FOLLOW)
    c.set_inputs(still(x, y_d(x) + 0.02)(0.0))
    c.initialize(0.0)
    for i in range(2000):  # settled: the transient is ~e^-46 (see below)
        c.do_step(i * h, h)
    before = c.get_outputs()
    c.set_inputs({"pos_x_m": x + 0.03, "vel_x_m_per_s": 0.2})  # moves X_v: y_d(x + 0.03) != y_d(x)
    after = c.get_outputs()
    assert after["force_y_N"] == before["force_y_N"] and after["force_z_N"] == before["force_z_N"]
    assert after["force_x_N"] != before["force_x_N"]  # direct: K_c (x_a - X) + D_c (v_a - V)
    seen_x = x if delayed else x + 0.03  # the delayed human still sees the robot at x
    assert c.get_variables(["voluntary_y_m"])["voluntary_y_m"] == pytest.approx(y_d(seen_x), abs=1e-15)
    c.do_step(2000 * h, h)
    change_y = abs(c.get_outputs()["force_y_N"] - before["force_y_N"])  # through the hand state
    if delayed:
        assert change_y < 1e-9 and c.get_variables(["voluntary_y_m"])["voluntary_y_m"] == y_d(x)
    else:
        assert change_y > 1e-3
    c.terminate()


# ----------------------------------------------------------------------------- follow mode, closed forms


@pytest.mark.parametrize("name", ["msd_human", "msd_human_delayed"])
def test_follow_robot_still_on_the_path_gets_no_force(name):
    """X on the path, V = 0: X_v = X, V_v = 0; the hand grips at X with v_a = 0, so x_a = X is the
    equilibrium and F = 0 (here exactly, from the grip on)."""
    x = -0.45
    out = run(name, FOLLOW, still(x, y_d(x)), 2.0, 1e-3, FORCES + LOCALS)
    np.testing.assert_allclose(out[:, 1:4], 0.0, rtol=0, atol=1e-6)
    np.testing.assert_allclose(out[-1, 4:7], [x, y_d(x), Z], rtol=0, atol=1e-15)  # X_v at the robot's x
    np.testing.assert_allclose(out[-1, 7:10], [x, y_d(x), Z], rtol=0, atol=1e-9)  # hand on the handle
    assert out[-1, 10] == 0.0 and out[-1, 11] == 0.0  # no period drawn; the iteration started at 0


@pytest.mark.parametrize("d", [0.03, -0.012])
def test_follow_robot_still_off_the_path_is_pushed_back_by_the_series_springs(d):
    """X = (x, y_d(x) + d, plane_z), V = 0: X_v = (x, y_d(x), plane_z). At rest the arm and contact
    springs are in series: K (y_v - y_a) = K_c (y_a - Y), so F_y = -(K K_c / (K + K_c)) d, F_x = F_z = 0.
    Settling: m = 1.5 kg on K + K_c = 2200 N/m with D + D_c = 70 N s/m, decay rate (D + D_c) / 2m
    = 23 1/s: after 2 s the transient is ~e^-46 of d K_c."""
    x = -0.45
    out = run("msd_human", FOLLOW, still(x, y_d(x) + d), 2.0, 1e-3, FORCES + ["hand_y_m"])
    fx, fy, fz, hand_y = out[-1, 1:]
    assert fy == pytest.approx(-K_SERIES * d, rel=1e-6)
    assert abs(fx) < 1e-9 and abs(fz) < 1e-9
    assert hand_y == pytest.approx(y_d(x) + d * KC / (K + KC), rel=0, abs=1e-9)
    assert np.all(np.abs(out[1500:, 2] + K_SERIES * d) < 1e-6 * abs(K_SERIES * d))


def test_follow_clamps_the_voluntary_point_to_the_path_ends():
    """Robot still beyond x_end (and before x_start): X_v = (x_end, y_d(x_end), plane_z) (resp. x_start),
    V_v = 0; the series springs pull it back along x: F_x = -(K K_c / (K + K_c)) (X_x - x_end)."""
    for end, beyond in ((X1, 0.05), (X0, -0.02)):
        x = end + beyond
        out = run("msd_human", FOLLOW, still(x, y_d(end)), 2.0, 1e-3, FORCES + LOCALS[:3])
        fx, fy, fz = out[-1, 1:4]
        assert fx == pytest.approx(-K_SERIES * beyond, rel=1e-6) and abs(fy) < 1e-9 and abs(fz) < 1e-9
        np.testing.assert_allclose(out[-1, 4:7], [end, y_d(end), Z], rtol=0, atol=1e-15)
    # robot moving on beyond x_end at speed u: X_v stays at the end point and V_v = 0 (the clamped
    # branch), so the arm holds the hand back. Steady ramp x_a = alpha + beta t, no acceleration:
    #   K (x_end - x_a) - D beta = K_c (x_a - X_h) + D_c (beta - u)
    # t terms: beta = K_c u / (K + K_c). X_h = X - u h / 2 is the robot as the step sees it (held over
    # each step: the half-step lag of the zero-order hold). Output at t_k: F_x = K_c (x_a - X) + D_c (beta - u).
    # Neglected: the ripple within a step, O((K + K_c) u h^2 / m) on v_a, ~3e-4 N here.
    u, h, t_end = 0.05, 1e-3, 2.0
    out = run("msd_human", FOLLOW, on_path(X1 + 0.01, u), t_end, h, FORCES + LOCALS[:3])
    np.testing.assert_allclose(out[:, 4:7], np.tile([X1, y_d(X1), Z], (len(out), 1)), rtol=0, atol=1e-15)
    x_robot = X1 + 0.01 + u * t_end
    beta = KC * u / (K + KC)
    x_a = (K * X1 + KC * (x_robot - u * h / 2) - D * beta - DC * (beta - u)) / (K + KC)
    assert out[-1, 1] == pytest.approx(KC * (x_a - x_robot) + DC * (beta - u), rel=5e-5)
    assert out[-1, 1] < -20.0


@pytest.mark.parametrize("h", [1e-3, 1e-4])
def test_follow_robot_moving_along_the_path_gets_only_the_lag_force(h):
    """Robot on the path at constant x speed u: X(t) = (s, y_d(s), 0), s = -0.65 + u t, V = dX/dt.
    Then X_v = X and V_v = V, and with e = x_a - X (per axis; K_t = K + K_c, D_t = D + D_c)
        m e'' + D_t e' + K_t e = -m X''  (+ the zero-order hold of the inputs, below),
    F = K_c e + D_c e'. Two bounded sources, by hand:
    (a) mass lag: X_x'' = 0; Y(t) = y_d(s(t)) is a sinusoid of angular frequency Omega = omega u, so
        Y'' has amplitude A omega^2 u^2 and in steady state
        |F_y| <= |K_c + i D_c Omega| / |K_t - m Omega^2 + i D_t Omega| m A omega^2 u^2
        (u = 0.1 m/s: Omega = 1.05 rad/s, 0.9096 * 0.329 N = 0.299 N, i.e. about K_c / K_t of the
        hand's inertial force; the hand is pulled along by the arm spring, not pushed by the robot);
    (b) zero-order hold: over a step the model holds X(t_k) while the hand moves with V, which acts as
        an offset -V tau, tau in [0, h) (a half-step lag): |F_a| <= K_c |V_a|max h / 2
        (x: 2000 * 0.1 * h / 2 = 0.1 N at h = 1 ms, 0.01 N at 0.1 ms; y: |V_y| <= A omega u).
    The transient after the grip (e = 0) decays like e^{-23 t}: checked from t = 1 s on.
    So |F_x| <= (b)_x, |F_y| <= (a) + (b)_y, F_z = 0; with 1 % for the ripple and the neglected terms.
    At 0.1 ms (a) dominates and the peak of F_y must also reach 98 % of (a)."""
    u = 0.1
    out = run("msd_human", FOLLOW, on_path(-0.65, u), 3.0, h)
    late = out[out[:, 0] >= 1.0]
    big_omega = OMEGA * u
    mass_lag = (
        abs(complex(KC, DC * big_omega))
        / abs(complex(K + KC - M * big_omega**2, (D + DC) * big_omega))
        * M
        * A
        * OMEGA**2
        * u**2
    )
    assert 0.29 < mass_lag < 0.31
    hold_x, hold_y = KC * u * h / 2, KC * A * OMEGA * u * h / 2
    fx, fy, fz = np.abs(late[:, 1:]).max(axis=0)
    assert fx <= 1.01 * hold_x
    assert fy <= 1.01 * (mass_lag + hold_y)
    assert fz == 0.0
    assert np.mean(late[:, 1]) == pytest.approx(-hold_x, rel=0.01)  # the half-step lag, exactly on x
    if h <= 1e-4:
        assert fy >= 0.98 * mass_lag


# ----------------------------------------------------------------------------- time mode unchanged


def time_mode_inputs(t):
    """A moving robot, two new iterations and a release: every branch of the time mode."""
    k = 0 if t < 0.4 - 1e-9 else (1 if t < 0.8 - 1e-9 else 2)
    return {
        "pos_x_m": -0.68 + 0.2 * t,
        "pos_y_m": 0.4 + 0.05 * math.sin(4 * t),
        "pos_z_m": 0.01 * t,
        "vel_x_m_per_s": 0.2,
        "vel_y_m_per_s": 0.2 * math.cos(4 * t),
        "vel_z_m_per_s": 0.01,
        "iteration": k,
        "learning": 0.0 if 0.6 - 1e-9 <= t < 0.7 - 1e-9 else 1.0,
    }


TIME_PARAMS = {"period_s": 0.5, "period_spread": 0.3, "seed": 7}


@pytest.fixture(scope="module")
def reference_fmus(tmp_path_factory):
    """msd_human(_delayed) built from the sources of REFERENCE_COMMIT (before progression_mode),
    with the build module of that commit (its FMUs had a hand-written modelDescription.xml)."""
    import importlib.util

    try:
        tar = subprocess.run(
            ["git", "-C", str(REPO), "archive", REFERENCE_COMMIT, "fmus", "wpl_mbd/fmu_build.py"],
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        pytest.skip(f"the reference sources of {REFERENCE_COMMIT[:7]} are not available: {e}")
    root = tmp_path_factory.mktemp("reference")
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(root, filter="data")
    spec = importlib.util.spec_from_file_location("reference_fmu_build", root / "wpl_mbd" / "fmu_build.py")
    fmu_build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fmu_build)  # its FMUS_DIR is root / "fmus"
    return fmu_build.build_fmus(["msd_human", "msd_human_delayed"], out_dir=root / "build", force=True)


@pytest.mark.parametrize("name", ["msd_human", "msd_human_delayed"])
def test_time_mode_is_the_default_and_unchanged(name, reference_fmus):
    """progression_mode 0, absent, and the model before the parameter existed: the same bits.
    msd_human_delayed is compared with the reference msd_human: the contact no longer uses the
    delayed robot state, and in time mode nothing else does, so model (c) = model (b) there."""
    names = FORCES + LOCALS
    default = run(name, TIME_PARAMS, time_mode_inputs, 1.2, 1e-3, names)
    explicit = run(name, {**TIME_PARAMS, "progression_mode": 0}, time_mode_inputs, 1.2, 1e-3, names)
    reference = run(str(reference_fmus["msd_human"]), TIME_PARAMS, time_mode_inputs, 1.2, 1e-3, names)
    assert np.abs(default[:, 1:4]).max() > 1.0 and len(set(default[:, -2])) == 3  # three periods T_k
    np.testing.assert_array_equal(explicit, default)
    np.testing.assert_array_equal(reference, default)
    follow = run(name, {**TIME_PARAMS, **FOLLOW}, time_mode_inputs, 1.2, 1e-3, names)
    assert np.abs(follow[:, 1:4] - default[:, 1:4]).max() > 1.0  # the parameter does act


# ----------------------------------------------------------------------------- delayed model


# binary-exact times, so that t - d falls exactly on a recorded communication point
H2 = 2.0**-10
D2 = 154 * H2  # 0.150390625 s


def test_follow_delayed_human_with_a_still_robot_is_the_undelayed_one():
    """A still robot is perceived where it is: with the robot held off the path, the delayed and the
    undelayed human give the same forces (from the grip on; in particular after the delay) and the
    same steady state F_y = -(K K_c / (K + K_c)) d."""
    x, off = -0.45, 0.03
    names = FORCES + LOCALS[:6]
    delayed = run("msd_human_delayed", {**FOLLOW, "reaction_delay_s": D2}, still(x, y_d(x) + off), 2.0, H2, names)
    undelayed = run("msd_human", FOLLOW, still(x, y_d(x) + off), 2.0, H2, names)
    np.testing.assert_array_equal(delayed, undelayed)
    assert delayed[-1, 2] == pytest.approx(-K_SERIES * off, rel=1e-6)


def test_follow_delayed_human_sees_a_step_late_but_the_contact_reacts_at_once():
    """Robot still on the path at x0 (hand at rest on the handle, F = 0), then at t0 stepped to
    (x1, y_d(x1) + off) and held. Closed forms:
    - the contact is not delayed: at the step instant the hand has not moved yet, so both models
      give F = -K_c (X(t0) - X(t0^-)) at once (direct feedthrough);
    - the perception is: the voluntary point of the delayed model is the undelayed one shifted by d,
      X_v = path point at x0 for t < t0 + d, at x1 from t0 + d on (exactly, t - d on the grid);
    - the forces differ while the delayed human still aims at the old point, and once the delay has
      passed both settle to the same steady state F = (0, -(K K_c / (K + K_c)) off, 0)."""
    x0, x1, off, t0, t_end = -0.45, -0.42, 0.02, 512 * H2, 3.0

    def robot(t):
        x, y = (x0, y_d(x0)) if t < t0 else (x1, y_d(x1) + off)
        return {
            "pos_x_m": x,
            "pos_y_m": y,
            "pos_z_m": Z,
            "vel_x_m_per_s": 0.0,
            "vel_y_m_per_s": 0.0,
            "vel_z_m_per_s": 0.0,
        }

    names = FORCES + LOCALS[:6]
    delayed = run("msd_human_delayed", {**FOLLOW, "reaction_delay_s": D2}, robot, t_end, H2, names)
    undelayed = run("msd_human", FOLLOW, robot, t_end, H2, names)
    t = delayed[:, 0]
    i0 = int(np.flatnonzero(t == t0)[0])
    step = np.array([x1 - x0, y_d(x1) + off - y_d(x0), 0.0])
    assert abs(step[1]) > 0.05
    for out in (delayed, undelayed):
        np.testing.assert_allclose(out[i0 - 1, 1:4], 0.0, rtol=0, atol=1e-6)  # at rest before the step
        np.testing.assert_allclose(out[i0, 1:4], -KC * step, rtol=0, atol=1e-6)  # the contact at once
    # voluntary point: the undelayed one shifted by d = 154 steps, and the closed form
    lag = 154
    np.testing.assert_array_equal(delayed[lag:, 4:7], undelayed[:-lag, 4:7])
    seen_x = np.where(t < t0 + D2, x0, x1)
    np.testing.assert_array_equal(delayed[:, 4], seen_x)
    np.testing.assert_allclose(delayed[:, 5], [y_d(s) for s in seen_x], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(undelayed[:, 4], np.where(t < t0, x0, x1))
    # the models differ while the delayed human aims at the old point ...
    assert np.abs(delayed[i0 + 1 : i0 + lag, 1:3] - undelayed[i0 + 1 : i0 + lag, 1:3]).max() > 1.0
    # ... and settle to the same steady state, with bounded forces all along
    for out in (delayed, undelayed):
        np.testing.assert_allclose(out[-1, 1:4], [0.0, -K_SERIES * off, 0.0], rtol=0, atol=1e-6)
        assert np.abs(out[:, 1:4]).max() <= KC * np.abs(step).max() + 1e-6
    np.testing.assert_allclose(delayed[-1, 1:], undelayed[-1, 1:], rtol=0, atol=1e-9)
