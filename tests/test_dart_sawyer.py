"""DartSawyer: DART's dynamics checked against an independent URDF model, and the closed loop
of the Cartesian impedance law (paper Eq. 1-3) against its predictions.

The reference model below parses ``models/sawyer.urdf`` with ElementTree and computes forward
kinematics, Jacobians, g(q), M(q) and c(q, dq) with numpy only (no DART, no wpl_mbd code).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import dartpy as dart
import numpy as np
import pytest
from scipy.optimize import least_squares

from wpl_mbd.components.dart_sawyer import DartSawyer
from wpl_mbd.components.sawyer_model import load_skeleton
from wpl_mbd.errors import ComponentError, ConfigError

URDF = Path(__file__).resolve().parents[1] / "models" / "sawyer.urdf"
GRAVITY = 9.81
H = 0.001


# -- independent reference model ---------------------------------------------------------
def _vec(text, default="0 0 0"):
    return np.array([float(v) for v in (text or default).split()])


def _rpy(rpy):
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx  # URDF: fixed-axis roll, pitch, yaw


def _axis_angle(axis, angle):
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


class UrdfChain:
    """Serial chain world -> right_hand read from the URDF; every link's inertial included."""

    def __init__(self, path=URDF):
        root = ET.parse(path).getroot()
        self.links = {}
        for link in root.findall("link"):
            inertial = link.find("inertial")
            if inertial is None:
                continue
            origin = inertial.find("origin")
            inertia = inertial.find("inertia").attrib
            i = {k: float(v) for k, v in inertia.items()}
            self.links[link.get("name")] = dict(
                mass=float(inertial.find("mass").get("value")),
                com=_vec(origin.get("xyz")),
                rot=_rpy(_vec(origin.get("rpy"))),
                inertia=np.array(
                    [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
                ),
            )
        joints = {j.find("child").get("link"): j for j in root.findall("joint")}
        chain, link = [], "right_hand"
        while link in joints:
            chain.append(joints[link])
            link = joints[link].find("parent").get("link")
        self.joints = []
        for j in reversed(chain):
            origin, limit = j.find("origin"), j.find("limit")
            self.joints.append(
                dict(
                    type=j.get("type"),
                    child=j.find("child").get("link"),
                    pos=_vec(origin.get("xyz")),
                    rot=_rpy(_vec(origin.get("rpy"))),
                    axis=_vec(j.find("axis").get("xyz") if j.find("axis") is not None else "0 0 1"),
                    effort=float(limit.get("effort")) if limit is not None else None,
                    lower=float(limit.get("lower")) if limit is not None else None,
                    upper=float(limit.get("upper")) if limit is not None else None,
                )
            )
        self.revolute = [j for j in self.joints if j["type"] == "revolute"]
        self.effort = np.array([j["effort"] for j in self.revolute])
        self.lower = np.array([j["lower"] for j in self.revolute])
        self.upper = np.array([j["upper"] for j in self.revolute])

    def frames(self, q):
        """World pose (R, p) of every link and world axis/point of every revolute joint."""
        rot, pos, k = np.eye(3), np.zeros(3), 0
        poses, axes = {}, []
        for j in self.joints:
            pos, rot = pos + rot @ j["pos"], rot @ j["rot"]
            if j["type"] == "revolute":
                axes.append((rot @ j["axis"], pos.copy()))
                rot = rot @ _axis_angle(j["axis"], q[k])
                k += 1
            poses[j["child"]] = (rot, pos)
        return poses, axes

    def point_jacobian(self, q, link, offset):
        """Linear and angular Jacobian (3x7 each) of a point fixed in ``link``."""
        poses, axes = self.frames(q)
        rot, pos = poses[link]
        point = pos + rot @ offset
        order = [j["child"] for j in self.joints]
        jv, jw = np.zeros((3, 7)), np.zeros((3, 7))
        k = 0
        for j in self.joints:
            if j["type"] != "revolute":
                continue
            if order.index(j["child"]) <= order.index(link):  # joint k moves the link
                axis, at = axes[k]
                jv[:, k], jw[:, k] = np.cross(axis, point - at), axis
            k += 1
        return jv, jw, point

    def hand_position(self, q):
        poses, _ = self.frames(q)
        return poses["right_hand"][1]

    def gravity(self, q):
        """g(q) = sum_i m_i J_com,i^T (0, 0, g): the holding torque."""
        tau = np.zeros(7)
        for name, link in self.links.items():
            if name in (j["child"] for j in self.joints):
                jv, _, _ = self.point_jacobian(q, name, link["com"])
                tau += link["mass"] * GRAVITY * jv[2]
        return tau

    def mass_matrix(self, q):
        """M(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_i R_i^T Jw_i (COM Jacobians)."""
        poses, _ = self.frames(q)
        mass = np.zeros((7, 7))
        for name, link in self.links.items():
            if name not in poses:
                continue
            jv, jw, _ = self.point_jacobian(q, name, link["com"])
            r = poses[name][0] @ link["rot"]
            mass += link["mass"] * jv.T @ jv + jw.T @ r @ link["inertia"] @ r.T @ jw
        return mass

    def coriolis(self, q, dq, eps=1e-6):
        """c = C(q, dq) dq from Christoffel symbols of M (central differences)."""
        dm = [(self.mass_matrix(q + eps * e) - self.mass_matrix(q - eps * e)) / (2 * eps) for e in np.eye(7)]
        mdot = sum(dm[k] * dq[k] for k in range(7))
        return mdot @ dq - 0.5 * np.array([dq @ dm[i] @ dq for i in range(7)])

    def task_mass_matrix(self, q):
        jv, _, _ = self.point_jacobian(q, "right_hand", np.zeros(3))
        return np.linalg.inv(jv @ np.linalg.solve(self.mass_matrix(q), jv.T))


@pytest.fixture(scope="module")
def ref():
    return UrdfChain()


@pytest.fixture(scope="module")
def robot():
    return DartSawyer("robot")


def random_poses(ref, n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.uniform(ref.lower + 0.2, ref.upper - 0.2) for _ in range(n)]


def make(**parameters):
    r = DartSawyer("robot", **parameters)
    r.initialize(0.0)
    return r


def run(r, seconds, **inputs):
    """Hold ``inputs`` and step; return the task-frame hand positions after every 1 ms step."""
    r.set_inputs(inputs)
    out = []
    for _ in range(round(seconds / H)):
        r.do_step(r.t, H)
        o = r.get_outputs()
        out.append([o["pos_x_m"], o["pos_y_m"], o["pos_z_m"]])
    return np.array(out)


def ref_at(x, y, z=0.0):
    return {"ref_pos_x_m": x, "ref_pos_y_m": y, "ref_pos_z_m": z}


# -- the robot description ----------------------------------------------------------------
def test_urdf_copy_keeps_provenance_and_licence(ref):
    text = URDF.read_text()
    assert "Generated from RethinkRobotics/sawyer_robot" in text
    assert "Licence: Apache License 2.0 (RethinkRobotics/sawyer_robot)" in text
    assert [j["child"] for j in ref.revolute] == [f"right_l{i}" for i in range(7)]
    assert ref.effort.tolist() == [80, 80, 40, 40, 9, 9, 9]


# -- DART's dynamics against the independent model --------------------------------------
def test_gravity_torque_matches_independent_urdf_model(ref, robot):
    for q in random_poses(ref, 6):
        np.testing.assert_allclose(robot.gravity(q), ref.gravity(q), rtol=0, atol=1e-6)


def test_mass_matrix_and_coriolis_match_independent_urdf_model(ref, robot):
    rng = np.random.default_rng(1)
    for q in random_poses(ref, 3, seed=1):
        dq = rng.uniform(-1, 1, 7)
        np.testing.assert_allclose(robot.mass_matrix(q), ref.mass_matrix(q), rtol=0, atol=1e-7)
        np.testing.assert_allclose(robot.coriolis(q, dq), ref.coriolis(q, dq), rtol=0, atol=1e-6)


def test_holding_the_independent_gravity_torque_keeps_the_arm_still(ref):
    for q in random_poses(ref, 4, seed=2):
        world = dart.simulation.World()
        world.setTimeStep(H)
        skel = load_skeleton(URDF)
        skel.setPositions(q)
        world.addSkeleton(skel)
        tau = ref.gravity(q)
        for _ in range(500):
            skel.setForces(tau)
            world.step()
        assert np.abs(skel.getVelocities()).max() < 1e-5
        assert np.abs(skel.getPositions() - q).max() < 1e-5


def test_linear_jacobian_matches_finite_differences_of_own_fk(ref, robot):
    eps = 1e-6
    for q in random_poses(ref, 5, seed=3):
        fd = np.column_stack(
            [(ref.hand_position(q + eps * e) - ref.hand_position(q - eps * e)) / (2 * eps) for e in np.eye(7)]
        )
        np.testing.assert_allclose(robot.linear_jacobian(q), fd, rtol=0, atol=1e-8)
        np.testing.assert_allclose(robot.hand_position(q), ref.hand_position(q), rtol=0, atol=1e-12)


# -- the component ------------------------------------------------------------------------
def test_description_and_start_at_rest_on_the_start_point():
    d = DartSawyer.description
    assert d.feedthrough == frozenset()
    assert [p.name for p in d.inputs if p.required] == ["ref_pos_x_m", "ref_pos_y_m", "ref_pos_z_m"]
    assert d.output_names[:6] == ("pos_x_m", "pos_y_m", "pos_z_m", "vel_x_m_per_s", "vel_y_m_per_s", "vel_z_m_per_s")
    assert d.output_names[6:] == tuple(f"q_right_j{i}_rad" for i in range(7))
    r = make(start_x_m=-0.7, start_y_m=0.44)
    out = r.get_outputs()
    assert [out["pos_x_m"], out["pos_y_m"], out["pos_z_m"]] == pytest.approx([-0.7, 0.44, 0.0], abs=1e-8)
    pos = run(r, 0.5, **ref_at(-0.7, 0.44))
    assert np.abs(pos - [-0.7, 0.44, 0.0]).max() < 1e-6
    assert np.abs(r.dq).max() < 1e-5


def test_reference_step_in_y_settles_as_eq3_predicts(ref):
    """Lambda e'' + K_v e' + K_p e = 0 (Eq. 3) for a 5 mm step in y, fitted as a 2nd-order system.

    Prediction: zeta = K_v / (2 sqrt(K_p Lambda_yy)), w_n = sqrt(K_p / Lambda_yy), Lambda from the
    independent model. Tolerance 5 %, from three effects quantified here: (1) the 1 kHz explicit
    control loop shifts zeta and w_n by O(zeta w_n h) -- measured +1.2 % (zeta) and +2.7 % (w_n),
    halving with h; (2) the coupling of y with x, z through Lambda's off-diagonal terms, bounded
    by Lambda_yy (Lambda^-1)_yy - 1 < 1 % at this pose (asserted); (3) Lambda_yy changes by < 0.1 %
    over the 5 mm motion (asserted).
    """
    kp, kv, x0, y0, step = 2000.0, 20.0, -0.22, 0.44, 0.005
    r = make(stiffness_xy_N_per_m=kp, damping_xy_N_s_per_m=kv, start_x_m=x0, start_y_m=y0)
    lam0 = ref.task_mass_matrix(r.q)
    assert lam0[1, 1] * np.linalg.inv(lam0)[1, 1] - 1 < 0.01
    y = run(r, 0.8, **ref_at(x0, y0 + step))[:, 1] - y0
    assert abs(ref.task_mass_matrix(r.q)[1, 1] / lam0[1, 1] - 1) < 1e-3
    t = H * np.arange(1, len(y) + 1)

    def response(p):
        zeta, wn, a = p
        wd = wn * math.sqrt(1 - zeta**2)
        return a * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)))

    fit = least_squares(lambda p: response(p) - y, [0.5, 50.0, step], bounds=([0.01, 1, 0], [0.99, 1e3, 1]))
    zeta, wn, final = fit.x
    zeta_pred, wn_pred = kv / (2 * math.sqrt(kp * lam0[1, 1])), math.sqrt(kp / lam0[1, 1])
    assert np.sqrt(np.mean(fit.fun**2)) < 0.01 * step  # the response is 2nd order
    assert final == pytest.approx(step, rel=1e-3)
    assert zeta == pytest.approx(zeta_pred, rel=0.05)
    assert wn == pytest.approx(wn_pred, rel=0.05)
    overshoot = y.max() / step - 1
    assert overshoot == pytest.approx(math.exp(-math.pi * zeta_pred / math.sqrt(1 - zeta_pred**2)), abs=0.02)


def test_compliant_static_displacement_is_force_over_stiffness_and_plane_holds():
    k, force = 2000.0, np.array([12.0, 16.0, 0.0])  # 20 N in the plane
    r = make(mode="compliant", stiffness_xy_N_per_m=k)
    pos = run(
        r,
        1.5,
        **ref_at(0.0, 0.5),
        **{
            "ext_force_x_N": force[0],
            "ext_force_y_N": force[1],
            "meas_force_x_N": force[0],
            "meas_force_y_N": force[1],
        },
    )  # compliant mode ignores the sensor
    np.testing.assert_allclose(pos[-1, :2] - [0.0, 0.5], force[:2] / k, rtol=1e-3)
    assert np.abs(pos[:, 2]).max() < 1e-3


def test_zero_xy_stiffness_lets_the_force_move_the_arm_at_force_over_damping():
    """The paper's impedance baseline: K_p,xy = 0, some damping; z stays in the plane."""
    kv, force = 100.0, np.array([0.0, -20.0, 0.0])
    r = make(mode="compliant", stiffness_xy_N_per_m=0.0, damping_xy_N_s_per_m=kv)
    pos = run(r, 0.6, **ref_at(0.0, 0.5), ext_force_y_N=force[1])
    vel = r.get_outputs()["vel_y_m_per_s"]
    assert vel == pytest.approx(force[1] / kv, rel=0.02)
    assert pos[-1, 1] < 0.5 - 0.08
    assert np.abs(pos[:, 2]).max() < 1e-3


def test_tracking_mode_cancels_the_measured_force():
    force = {"ext_force_x_N": 12.0, "ext_force_y_N": -16.0, "ext_force_z_N": 5.0}
    measured = {k.replace("ext", "meas"): v for k, v in force.items()}
    r = make(mode="tracking")
    pos = run(r, 1.0, **ref_at(0.0, 0.5), **force, **measured)
    assert np.abs(pos - [0.0, 0.5, 0.0]).max() < 1e-6
    # Without the sensor reading the same force displaces the hand by F / K_p.
    pos = run(r, 1.5, **{k: 0.0 for k in measured})
    np.testing.assert_allclose(pos[-1] - [0.0, 0.5, 0.0], [12.0 / 2000, -16.0 / 2000, 5.0 / 5000], rtol=1e-3)


def test_commanded_and_applied_torques_stay_within_the_urdf_effort_limits(ref):
    """A 10 cm reference step saturates the law; DART must still get clipped torques only."""
    force = np.array([-40.0, 0.0, 0.0])
    r = make()
    r.set_inputs({**ref_at(0.1, 0.5), "ext_force_x_N": force[0]})
    peak = np.zeros(7)
    for _ in range(500):
        q, dq = r.q, r.dq
        r.do_step(r.t, H)
        assert np.all(np.abs(r.last_torque) <= ref.effort)
        assert np.all((r.q > ref.lower) & (r.q < ref.upper))  # no joint-limit impulses
        # The torque DART applied, recovered from the motion: M ddq + c + g - J_v^T F_ext.
        applied = (
            ref.mass_matrix(q) @ (r.dq - dq) / H
            + r.coriolis(q, dq)
            + ref.gravity(q)
            - ref.point_jacobian(q, "right_hand", np.zeros(3))[0].T @ force
        )
        np.testing.assert_allclose(applied, r.last_torque, rtol=0, atol=1e-6)
        peak = np.maximum(peak, np.abs(applied) / ref.effort)
    assert r.saturated_steps > 0  # the law did ask for more than the limits
    assert peak.max() == pytest.approx(1.0, abs=1e-6)
    out = r.get_outputs()  # recovered: at the reference, displaced by F / K_p (sensor reads 0)
    assert [out["pos_x_m"], out["pos_y_m"]] == pytest.approx([0.1 - 40.0 / 2000.0, 0.5], abs=1e-5)


def test_default_task_origin_reaches_both_paper_paths():
    """Tracking at 0.1 m/s along the experiment and simulation paths (Sec. IV, V)."""
    xe = np.linspace(0.0, 0.56, 41)
    xs = np.linspace(-0.7, -0.1, 31)
    paths = [
        np.c_[xe, 0.18 * np.sin(np.pi * xe / 0.28) + 0.5],
        np.c_[xs, 0.2 * np.sin(10 / 3 * np.pi * (xs + 0.4)) + 0.44],
    ]
    for path in paths:
        r = make(start_x_m=path[0, 0], start_y_m=path[0, 1])
        lower, upper = r.model.q_lower, r.model.q_upper
        worst_error, worst_margin = 0.0, np.inf
        for a, b in zip(path[:-1], path[1:]):
            n = round(np.linalg.norm(b - a) / 0.1 / H)
            vel = (b - a) / (n * H)
            for k in range(n):
                p = a + vel * k * H
                r.set_inputs({**ref_at(*p), "ref_vel_x_m_per_s": vel[0], "ref_vel_y_m_per_s": vel[1]})
                r.do_step(r.t, H)
                if k % 10 == 0:
                    o = r.get_outputs()
                    worst_error = max(
                        worst_error, math.dist([o["pos_x_m"], o["pos_y_m"], o["pos_z_m"]], [*(p + vel * H), 0.0])
                    )
                    worst_margin = min(worst_margin, np.min(np.r_[r.q - lower, upper - r.q]))
        assert worst_error < 1e-3
        assert worst_margin > 0.5
        assert r.saturated_steps == 0


# -- errors -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "key, value, message",
    [
        ("stiffness_xy_N_per_m", -1.0, "stiffness_xy_N_per_m = -1.0: must be a number in [0, 100000] N/m"),
        ("damping_z_N_s_per_m", "high", "damping_z_N_s_per_m = 'high': must be a number in [0, 10000] N.s/m"),
        ("mode", "admittance", "mode = 'admittance': must be one of tracking, compliant"),
        ("control_period_s", 0.0, "control_period_s = 0.0: must be a number in [0.0001, 0.01] s"),
        (
            "damping_xy_N_s_per_m",
            400.0,
            "damping_xy_N_s_per_m = 400.0: must be <= 300 N.s/m with control_period_s "
            "= 0.001 s (stability of the explicit control law, Lambda >= 0.3 kg)",
        ),
        (
            "urdf_path",
            "/nonexistent.urdf",
            "urdf_path = '/nonexistent.urdf': must be the path of an existing URDF file",
        ),
        ("stifness_xy_N_per_m", 1.0, "stifness_xy_N_per_m = 1.0: unknown parameter; allowed: urdf_path, mode, "),
    ],
)
def test_bad_parameter_names_the_parameter_value_and_range(key, value, message):
    with pytest.raises(ConfigError) as info:
        DartSawyer("robot", **{key: value})
    assert str(info.value).startswith(f"component 'robot': {message}")
    assert info.value.key == key


def test_unreachable_start_point_is_a_config_error():
    with pytest.raises(
        ConfigError,
        match=re.escape(
            "start_x_m, start_y_m, start_z_m = [1.5, 0.5, 0.0]: not reachable with task origin [0.1, 0.0, 0.1] m"
        ),
    ):
        DartSawyer("robot", start_x_m=1.5)


def test_step_that_is_not_a_multiple_of_the_control_period_is_refused():
    r = make()
    r.set_inputs(ref_at(0.0, 0.5))
    r.do_step(0.0, 0.01)  # ten control periods
    with pytest.raises(ComponentError) as info:
        r.do_step(0.01, 0.0025)
    assert str(info.value) == (
        "component 'robot' at t = 0.01 s: communication step h = 0.0025 s is not a "
        "positive multiple of control_period_s = 0.001 s"
    )


# -- the optimised law against a straightforward implementation --------------------------
class ReferenceImpedance:
    """The law of DartSawyer's module docstring written plainly (linear rows first, np.linalg.inv,
    no precomputed maps), on a DART world of its own; for checking the optimised component."""

    def __init__(self, robot):
        p = robot.parameters
        self.tracking = p["mode"] == "tracking"
        self.h = p["control_period_s"]
        self.origin = np.array([p["task_origin_x_m"], p["task_origin_y_m"], p["task_origin_z_m"]])
        self.kp = np.array([p["stiffness_xy_N_per_m"]] * 2 + [p["stiffness_z_N_per_m"]])
        self.kv = np.array([p["damping_xy_N_s_per_m"]] * 2 + [p["damping_z_N_s_per_m"]])
        w_o = 2 * math.pi * p["orientation_natural_freq_Hz"]
        self.ko = (w_o**2, 2 * p["orientation_damping_ratio"] * w_o)
        w_n = 2 * math.pi * p["posture_natural_freq_Hz"]
        self.kn = (w_n**2, 2 * p["posture_damping_ratio"] * w_n)
        self.q_start = np.array(robot.q_start)
        self.world = dart.simulation.World()
        self.world.setTimeStep(self.h)
        self.world.setGravity(np.array([0.0, 0.0, -GRAVITY]))
        self.skel = load_skeleton(URDF)
        self.skel.setPositions(self.q_start)
        self.world.addSkeleton(self.skel)
        self.hand = self.skel.getBodyNode("right_hand")
        self.rot_start = np.array(self.hand.getWorldTransform().rotation())
        self.effort = np.array(self.skel.getForceUpperLimits())
        self.saturated_steps, self.max_abs_torque = 0, np.zeros(7)

    def torque(self, ref, ref_vel, ref_acc, f_meas):
        world, s, hand = dart.dynamics.Frame.World(), self.skel, self.hand
        q, dq = np.array(s.getPositions()), np.array(s.getVelocities())
        m = np.array(s.getMassMatrix())
        m_inv = np.linalg.inv(m)
        jv, jw = np.array(hand.getLinearJacobian(world)), np.array(hand.getAngularJacobian(world))
        jac = np.vstack((jv, jw))
        djac = np.vstack((hand.getLinearJacobianDeriv(world), hand.getAngularJacobianDeriv(world)))
        pose = hand.getWorldTransform()
        p, rot = np.array(pose.translation()), np.array(pose.rotation())
        e = p - (ref + self.origin)
        de = jv @ dq - ref_vel
        lam_inv = jv @ m_inv @ jv.T  # Lambda^-1
        a_pos = ref_acc + lam_inv @ (-self.kv * de - self.kp * e)
        skew = self.rot_start @ rot.T
        e_rot = 0.5 * np.array([skew[2, 1] - skew[1, 2], skew[0, 2] - skew[2, 0], skew[1, 0] - skew[0, 1]])
        a_rot = self.ko[0] * e_rot - self.ko[1] * (jw @ dq)
        tau0 = m @ (self.kn[0] * (self.q_start - q) - self.kn[1] * dq)
        lam6 = np.linalg.inv(jac @ m_inv @ jac.T)
        a6 = np.concatenate((a_pos, a_rot)) - djac @ dq - jac @ m_inv @ tau0
        tau = jac.T @ lam6 @ a6 + tau0 + np.array(s.getCoriolisForces()) + np.array(s.getGravityForces())
        if self.tracking:
            tau = tau - jv.T @ f_meas
        return tau

    def step(self, inputs):
        ref, ref_vel, ref_acc, f_ext, f_meas = _input_vectors(inputs)
        tau_law = self.torque(ref, ref_vel, ref_acc, f_meas)
        tau = np.clip(tau_law, -self.effort, self.effort)
        self.saturated_steps += bool(np.any(tau != tau_law))
        self.max_abs_torque = np.maximum(self.max_abs_torque, np.abs(tau))
        self.skel.setForces(tau)
        self.hand.setExtForce(f_ext, np.zeros(3), False, True)
        self.world.step()
        self.last_torque = tau

    def outputs(self):
        world = dart.dynamics.Frame.World()
        pos = np.array(self.hand.getWorldTransform().translation()) - self.origin
        vel = np.array(self.hand.getLinearVelocity(world, world))
        return np.concatenate((pos, vel, self.skel.getPositions()))


def _input_vectors(inputs):
    """ref_pos (task frame), ref_vel, ref_acc, ext_force, meas_force from an inputs dict."""
    ports = ("ref_pos_{}_m", "ref_vel_{}_m_per_s", "ref_acc_{}_m_per_s2", "ext_force_{}_N", "meas_force_{}_N")
    return [np.array([inputs.get(port.format(a), 0.0) for a in "xyz"]) for port in ports]


def _schedule(k):
    """Inputs at control step k: a moving reference (with velocity and acceleration), a human
    force that is off for a while, a sensor reading part of it, and a 10 cm reference jump at
    k = 150 that saturates the torques."""
    t = k * H
    force = [0.0, 0.0, 0.0] if 40 <= k < 80 else [15 * math.sin(20 * t), -10 + 30 * t, 4 * math.cos(9 * t)]
    x = 0.02 * math.sin(8 * t) + (0.1 if k >= 150 else 0.0)
    return {
        "ref_pos_x_m": x,
        "ref_pos_y_m": 0.5 + 0.01 * t,
        "ref_pos_z_m": 0.0,
        "ref_vel_x_m_per_s": 0.16 * math.cos(8 * t),
        "ref_vel_y_m_per_s": 0.01,
        "ref_acc_x_m_per_s2": -1.28 * math.sin(8 * t),
        "ref_acc_z_m_per_s2": 0.05,
        **{f"ext_force_{a}_N": v for a, v in zip("xyz", force)},
        **{f"meas_force_{a}_N": 0.8 * v for a, v in zip("xyz", force)},
    }


@pytest.mark.parametrize("mode", ["tracking", "compliant"])
def test_optimised_law_reproduces_a_straightforward_implementation(mode):
    """200 control steps: 100 communication steps of 1 ms, then 10 of 10 ms (inputs held)."""
    r = make(mode=mode, stiffness_xy_N_per_m=1500.0)
    ref = ReferenceImpedance(r)
    out_keys = DartSawyer.description.output_names
    k = 0
    for h, n in [(H, 1)] * 100 + [(10 * H, 10)] * 10:
        inputs = _schedule(k)
        r.set_inputs(inputs)
        out = r.get_outputs()
        np.testing.assert_allclose([out[name] for name in out_keys], ref.outputs(), rtol=0, atol=1e-9)
        if k in (0, 150):  # the public query too (base-frame reference)
            ref_pos, ref_vel, ref_acc, _, f_meas = _input_vectors(inputs)
            np.testing.assert_allclose(
                r.control_torque(ref_pos + r.origin, ref_vel, ref_acc, f_meas),
                ref.torque(ref_pos, ref_vel, ref_acc, f_meas),
                rtol=0,
                atol=1e-9,
            )
        r.do_step(r.t, h)
        for _ in range(n):
            ref.step(inputs)
        k += n
        np.testing.assert_allclose(r.last_torque, ref.last_torque, rtol=0, atol=1e-9)
    out = r.get_outputs()
    np.testing.assert_allclose([out[name] for name in out_keys], ref.outputs(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.max_abs_torque, ref.max_abs_torque, rtol=0, atol=1e-9)
    assert r.saturated_steps == ref.saturated_steps > 0


def test_gains_are_the_documented_ones_computed_by_hand():
    # anchors the gain formulas the reference implementation above shares with the component:
    # orientation 5 Hz, zeta 1: (w^2, 2 zeta w) = ((10 pi)^2, 20 pi); posture 2 Hz, zeta 0.7: ((4 pi)^2, 5.6 pi)
    robot = DartSawyer(
        "robot",
        stiffness_xy_N_per_m=300.0,
        damping_xy_N_s_per_m=40.0,
        stiffness_z_N_per_m=4000.0,
        damping_z_N_s_per_m=250.0,
        orientation_natural_freq_Hz=5.0,
        orientation_damping_ratio=1.0,
        posture_natural_freq_Hz=2.0,
        posture_damping_ratio=0.7,
    )
    assert robot.kp.tolist() == [300.0, 300.0, 4000.0] and robot.kv.tolist() == [40.0, 40.0, 250.0]
    assert robot.ko == pytest.approx((986.9604401089358, 62.83185307179586))
    assert robot.kn == pytest.approx((157.91367041742973, 17.592918860102842))


@pytest.mark.filterwarnings("ignore:overflow encountered in dot:RuntimeWarning")  # the 1e200 case, on purpose
def test_all_finite_is_every_entry_finite_also_when_the_square_overflows():
    from wpl_mbd.components.dart_sawyer import all_finite

    assert all_finite(np.array([0.1, -2.0, 3.0, 0.0, 1.5, -0.7, 2.9]))
    assert all_finite(np.array([1e200, -1e300, 0.0]))  # x.x overflows to inf, yet every entry is finite
    assert not all_finite(np.array([0.1, np.nan, 0.0]))
    assert not all_finite(np.array([np.inf, 0.0, 0.0]))
    assert not all_finite(np.array([1e200, -np.inf, 0.0]))


def test_leaving_out_the_collision_pass_changes_nothing():
    """The component takes its arm's shapes out of the world's collision group (one skeleton,
    self-collision off: no contact can arise). With them put back, 300 steps of a saturating
    schedule give the same states to the bit."""
    runs = []
    for keep_shapes in (False, True):
        r = make(mode="compliant", stiffness_xy_N_per_m=500.0)
        group = r._world.getConstraintSolver().getCollisionGroup()
        if keep_shapes:
            group.addShapeFramesOf(r._skel)
        assert (group.getNumShapeFrames() > 0) == keep_shapes
        rows = []
        for k in range(300):
            r.set_inputs(_schedule(k))
            r.do_step(r.t, H)
            rows.append(r.output_values() + r.last_torque.tolist())
        runs.append(np.array(rows))
    assert r.saturated_steps > 0
    np.testing.assert_array_equal(runs[0], runs[1])
