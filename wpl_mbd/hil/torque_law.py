"""The DART Sawyer's impedance law (``wpl_mbd/components/dart_sawyer.py``, Eq. 1-3), computed
from measured joint states for ``level = "torque"``.

With ``J = [J_v; J_w]`` at the measured ``q``, ``A = J M^-1 J^T`` (``Lambda6^-1``; its linear
block is ``Lambda^-1``), ``e = p - p_r``, ``e' = v - v_r`` (base frame)::

    a_p   = a_r + Lambda^-1 (-K_v e' - K_p e)                                  (Eq. 3)
    a_o   = w_o^2 e_R - 2 zeta_o w_o omega
    x     = w_n^2 (q_0 - q) - 2 zeta_n w_n dq,   tau_0 = M x
    tau   = J^T A^-1 ([a_p; a_o] - dJ dq - J x) + tau_0 + c(q, dq) + g(q)     (compliant mode)

clipped to the effort limits. The gains, posture ``q_0``, held orientation and task origin are
those of a :class:`DartSawyer` built with the same parameters (its public attributes, read
only). ``dJ dq`` is the directional derivative of ``J`` along ``dq`` by a forward difference
(``J(q + eps dq) - J(q)) / eps``, eps = 1e-6 s).
"""

from __future__ import annotations

import numpy as np

EPS_S = 1e-6


class ImpedanceLaw:
    def __init__(self, dart_parameters: dict) -> None:
        from ..components.dart_sawyer import DartSawyer, orientation_error

        params = {**dart_parameters, "mode": "compliant"}
        self.robot = DartSawyer("torque-law", **params)
        self._orientation_error = orientation_error
        r = self.robot
        self.model, self.origin = r.model, r.origin
        self.kp, self.kv, self.ko, self.kn = r.kp, r.kv, r.ko, r.kn
        self.q0, self.rot0, self.limits = r.q_start, r.rot_start, r.effort_limits

    def torque(self, q, dq, ref_task_m, ref_vel_m_per_s, ref_acc_m_per_s2=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Joint torques (N m, clipped) for the measured ``q``, ``dq`` and the task-frame reference."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        m = self.model
        jac = m.jacobian(q)  # linear rows first
        mass = m.mass_matrix(q)
        minv = np.linalg.inv(mass)
        a = jac @ minv @ jac.T
        twist = jac @ dq
        e = m.hand_position(q) - (np.asarray(ref_task_m, float) + self.origin)
        e_dot = twist[:3] - np.asarray(ref_vel_m_per_s, float)
        a_p = np.asarray(ref_acc_m_per_s2, float) + a[:3, :3] @ (-self.kv * e_dot - self.kp * e)
        a_o = self.ko[0] * self._orientation_error(self.rot0, m.hand_rotation(q)) - self.ko[1] * twist[3:]
        x = self.kn[0] * (self.q0 - q) - self.kn[1] * dq
        djdq = (m.jacobian(q + EPS_S * dq) - jac) @ dq / EPS_S
        tau = (
            jac.T @ np.linalg.solve(a, np.concatenate((a_p, a_o)) - djdq - jac @ x)
            + mass @ x
            + m.coriolis(q, dq)
            + m.gravity(q)
        )
        return np.clip(tau, -self.limits, self.limits)
