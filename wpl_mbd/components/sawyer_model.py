"""The Sawyer arm in DART: loading, dynamics and kinematics queries, inverse kinematics.

Thin wrappers over the dartpy skeleton API (``getMassMatrix``, ``getGravityForces``,
``getCoriolisForces``, ``BodyNode.getLinearJacobian``) for the 7-DOF chain
``right_j0 ... right_j6`` and the end-effector body ``right_hand``. All quantities are in
the robot base frame (= DART world: the URDF welds ``base`` to ``world`` at identity).
Dynamics convention (DART): ``M(q) ddq + c(q, dq) + g(q) = tau + J_v^T F_ext``.
"""

from __future__ import annotations

from pathlib import Path

import dartpy as dart
import numpy as np

from .urdf_check import check_urdf

#: Default robot description shipped with the package (copied from the reference data).
DEFAULT_URDF = Path(__file__).resolve().parents[2] / "models" / "sawyer.urdf"
JOINT_NAMES = tuple(f"right_j{i}" for i in range(7))
HAND = "right_hand"
#: Intera SDK neutral pose; the hand points down at about (0.45, 0.16, 0.216) m.
NEUTRAL_Q = np.array([0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161])


class IKError(RuntimeError):
    """Inverse kinematics did not converge (target out of reach or beyond joint limits)."""


def load_skeleton(urdf_path: str | Path) -> dart.dynamics.Skeleton:
    """Parse the URDF into a DART skeleton with 7 DOFs ``right_j0..6``.

    Position limits are enforced (DART joint-limit constraints: the hard stops). Velocity
    limits are removed, because DART would enforce them with constraint impulses that act
    like torques beyond the effort limits; the arm is torque-driven only.
    """
    check_urdf(urdf_path)  # one-line errors for an empty URDF, a bad mass, inertia or joint limit
    skel = dart.utils.DartLoader().parseSkeleton(str(urdf_path))
    if skel is None:
        raise ValueError(f"{urdf_path}: DART could not parse the URDF")
    names = tuple(skel.getDof(i).getName() for i in range(skel.getNumDofs()))
    if names != JOINT_NAMES or skel.getBodyNode(HAND) is None:
        raise ValueError(f"{urdf_path}: expected DOFs {JOINT_NAMES} and body '{HAND}', got {names}")
    for name in JOINT_NAMES:
        skel.getJoint(name).setLimitEnforcement(True)
    skel.setVelocityLowerLimits(np.full(7, -np.inf))
    skel.setVelocityUpperLimits(np.full(7, np.inf))
    return skel


class SawyerModel:
    """Kinematics and dynamics of the Sawyer at a given state, on a skeleton of its own.

    Every query sets the state it is given, so use a model that no world is stepping, or
    call the methods without ``q`` to read the skeleton's current state.
    """

    def __init__(self, urdf_path: str | Path = DEFAULT_URDF, skeleton=None) -> None:
        self.skeleton = skeleton if skeleton is not None else load_skeleton(urdf_path)
        self.hand = self.skeleton.getBodyNode(HAND)
        self._world = dart.dynamics.Frame.World()
        s = self.skeleton
        self.q_lower = np.array(s.getPositionLowerLimits())
        self.q_upper = np.array(s.getPositionUpperLimits())
        self.effort_limits = np.array(s.getForceUpperLimits())  # N m, symmetric in the URDF

    # -- state ---------------------------------------------------------------------------
    def _set(self, q, dq=None) -> None:
        if q is not None:
            self.skeleton.setPositions(np.asarray(q, dtype=float))
        if dq is not None:
            self.skeleton.setVelocities(np.asarray(dq, dtype=float))

    # -- dynamics --------------------------------------------------------------------------
    def mass_matrix(self, q=None) -> np.ndarray:
        """Joint-space mass matrix M(q), 7x7, kg m^2."""
        self._set(q)
        return np.array(self.skeleton.getMassMatrix())

    def gravity(self, q=None) -> np.ndarray:
        """Gravity torques g(q) (the torque that holds the arm still), N m."""
        self._set(q)
        return np.array(self.skeleton.getGravityForces())

    def coriolis(self, q=None, dq=None) -> np.ndarray:
        """Coriolis and centrifugal torques c(q, dq) = C(q, dq) dq, N m."""
        self._set(q, dq)
        return np.array(self.skeleton.getCoriolisForces())

    # -- kinematics ------------------------------------------------------------------------
    def hand_position(self, q=None) -> np.ndarray:
        """Origin of ``right_hand`` in the base frame, m."""
        self._set(q)
        return np.array(self.hand.getWorldTransform().translation())

    def hand_rotation(self, q=None) -> np.ndarray:
        """Rotation matrix of ``right_hand`` in the base frame (its z axis is the tool axis)."""
        self._set(q)
        return np.array(self.hand.getWorldTransform().rotation())

    def linear_jacobian(self, q=None) -> np.ndarray:
        """J_v(q), 3x7: hand origin velocity in the base frame = J_v dq."""
        self._set(q)
        return np.array(self.hand.getLinearJacobian(self._world))

    def angular_jacobian(self, q=None) -> np.ndarray:
        """J_w(q), 3x7: hand angular velocity in the base frame = J_w dq."""
        self._set(q)
        return np.array(self.hand.getAngularJacobian(self._world))

    def jacobian(self, q=None) -> np.ndarray:
        """J(q) = [J_v; J_w], 6x7 (linear rows first)."""
        self._set(q)
        jac = np.array(self.hand.getWorldJacobian(np.zeros(3)))  # DART: angular rows first
        return np.vstack((jac[3:], jac[:3]))

    def task_mass_matrix(self, q=None) -> np.ndarray:
        """Operational-space mass matrix of the hand position, Lambda = (J_v M^-1 J_v^T)^-1."""
        self._set(q)
        jv = self.linear_jacobian()
        return np.linalg.inv(jv @ np.linalg.solve(self.mass_matrix(), jv.T))

    # -- inverse kinematics ----------------------------------------------------------------
    def ik_seed(self, target_m) -> np.ndarray:
        """The neutral pose turned about ``right_j0`` toward the target's azimuth."""
        seed = NEUTRAL_Q.copy()
        hand0 = self.hand_position(NEUTRAL_Q)
        seed[0] = np.arctan2(target_m[1], target_m[0]) - np.arctan2(hand0[1], hand0[0])
        seed[0] = (seed[0] + np.pi) % (2 * np.pi) - np.pi
        return np.clip(seed, self.q_lower, self.q_upper)

    def solve_ik(
        self, target_m, q_seed=None, q_posture=None, margin_rad: float = 0.0, tol: float = 1e-9, max_iter: int = 400
    ) -> np.ndarray:
        """Joints that put the hand at ``target_m`` (base frame) pointing down (tool z = -z).

        Least squares (pseudo-inverse) on a 5-D task (position; tilt of the tool axis, i.e.
        angular x, y; yaw free) from ``q_seed`` (default
        :meth:`ik_seed`), with the redundancy pulled toward ``q_posture`` (default the
        seed) and the joints kept ``margin_rad`` inside their limits. Raises
        :class:`IKError` when the task error stays above ``tol``.
        """
        target = np.asarray(target_m, dtype=float)
        lo, hi = self.q_lower + margin_rad, self.q_upper - margin_rad
        q = np.clip(self.ik_seed(target) if q_seed is None else np.asarray(q_seed, float), lo, hi)
        q_posture = q.copy() if q_posture is None else np.asarray(q_posture, dtype=float)
        for _ in range(max_iter):
            self._set(q)
            err = np.concatenate((target - self.hand_position(), tilt_error(self.hand_rotation())))
            jac = np.vstack((self.linear_jacobian(), self.angular_jacobian()[:2]))
            jpinv = np.linalg.pinv(jac)
            null = (np.eye(7) - jpinv @ jac) @ (q_posture - q)
            if err @ err < tol**2 and null @ null < 1e-12:
                break
            step = jpinv @ err + 0.3 * null
            step *= min(1.0, 0.3 / max(np.abs(step).max(), 1e-12))  # at most 0.3 rad per joint
            q = np.clip(q + step, lo, hi)
        if err @ err < tol**2:
            return q
        raise IKError(
            f"no IK solution for hand at {target.tolist()} m pointing down (residual {np.sqrt(err @ err):.3g})"
        )


def tilt_error(rotation: np.ndarray) -> np.ndarray:
    """Angular x, y error that turns the tool axis (rotation[:, 2]) toward straight down.

    ``a x d`` with ``a`` the tool axis and ``d = (0, 0, -1)``; its z component is 0.
    """
    axis = rotation[:, 2]
    return np.array([-axis[1], axis[0]])


def apply_plant_dynamics(skel: dart.dynamics.Skeleton, plant) -> None:
    """Give the skeleton a plant's masses: link scale errors, then the payload on ``right_hand``.

    ``plant`` is a :class:`wpl_mbd.components.robot_plant.Plant`. Link ``right_l<i>`` gets its
    mass times ``mass_scale[i]`` (centre of mass kept) and its rotational inertia about the
    centre of mass times ``inertia_scale[i]``. The payload (mass, centre of mass and inertia in
    the ``right_hand`` frame) is merged into the ``right_hand`` body: the sum of the two
    spatial inertias about the body origin (DART's own parallel-axis algebra). Kinematics are
    unchanged, so Jacobians and the hand pose are the model's.
    """
    for i, (m_scale, i_scale) in enumerate(zip(plant.mass_scale, plant.inertia_scale)):
        body = skel.getBodyNode(f"right_l{i}")
        inertia = body.getInertia()
        body.setInertia(
            dart.dynamics.Inertia(inertia.getMass() * m_scale, inertia.getLocalCOM(), inertia.getMoment() * i_scale)
        )
    if plant.payload_mass_kg > 0 or np.any(plant.payload_inertia_kg_m2 != 0):
        hand = skel.getBodyNode(HAND)
        payload = dart.dynamics.Inertia(plant.payload_mass_kg, plant.payload_com_m, plant.payload_inertia_kg_m2)
        hand.setInertia(dart.dynamics.Inertia(hand.getInertia().getSpatialTensor() + payload.getSpatialTensor()))
