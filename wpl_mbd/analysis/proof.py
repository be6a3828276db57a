"""The convergence proof beyond the scalar case (ILC map A = I - Lambda K_h, Eq. 12-15).

* :func:`transient_growth`: sup_t ||A^t||_2 and the iteration count after which ||A^s||_2 <= r
  for every s >= t (the spectral radius alone is the asymptotic rate; non-normal A grows first).
* :func:`inverse_lambda_certificate`: with Lambda SPD and K SPD, P = Lambda^-1 gives
  A^T P A - P = -2K + K Lambda K = -K^(1/2) (2I - K^(1/2) Lambda K^(1/2)) K^(1/2), negative
  definite iff lambda_max(Lambda K) < 2; in the P-norm ||A||_P = max |1 - mu_i(Lambda K)| = rho,
  so the error decreases monotonically in ||E||_P = sqrt(E^T Lambda^-1 E). Checked numerically
  (residual of the identity) and the definiteness by eigenvalues.
* :func:`common_lyapunov`: K_h varying between iterations within a set: the same P = Lambda^-1
  works for every K of the set with lambda_max(Lambda^(1/2) K Lambda^(1/2)) < 2, so the switched
  map converges for any sequence in the set (common quadratic Lyapunov function).
* :func:`lifted_map`: waypoints coupled through the planned path: the force at the arrival at
  waypoint n depends on the earlier waypoints through the robot-human loop's lag; G maps lateral
  waypoint changes to the force-point changes (G = I for an ideal robot); E_(t+1) = (I - lambda K G) E_t.
* :func:`adam_step_bound`: Kingma & Ba's bound on one Adam update, times the updates per iteration,
  and the input-to-state bound of Adam + ILC: ||E_t|| <= rho^t ||E_0|| + B / (1 - rho).
* :func:`passivity`: Re of the admittance the human feels, V/F_h, with the measured-force
  cancellation (exact delay and sample-and-hold) and a robot-force delay; the bands where it is
  negative (the robot can give energy: stability with one human model does not cover all humans).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from .margins import HumanArm, RobotImpedance


def transient_growth(Lam: np.ndarray, K: np.ndarray, ratio: float = 0.05, t_max: int = 10000) -> dict:
    A = np.eye(K.shape[0]) - Lam @ K
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    norm_list = [1.0]  # ||A^t||_2, t = 0, 1, ...
    M = np.eye(A.shape[0])
    for _ in range(t_max):
        M = M @ A
        norm_list.append(float(np.linalg.norm(M, 2)))
        if rho < 1 and norm_list[-1] < 1e-3 * ratio and len(norm_list) > 5:
            break
        if norm_list[-1] > 1e150:  # growing without bound (rho >= 1): stop before the powers overflow
            norm_list[-1] = math.inf
            break
    norms = np.array(norm_list)
    above = np.nonzero(norms > ratio)[0]
    t_ratio = int(above[-1] + 1) if above.size and above[-1] + 1 < norms.size else (0 if not above.size else None)
    t_rho = int(math.ceil(math.log(ratio) / math.log(rho))) if 0 < rho < 1 else None
    ev = np.linalg.eigvalsh(0.5 * (Lam + Lam.T)) if np.allclose(Lam, Lam.T) else None
    cond = float(ev[-1] / ev[0]) if ev is not None and ev[0] > 0 else math.inf
    return {
        "spectral_radius": rho,
        "sup_norm": float(np.max(norms)),
        "sup_at_iteration": int(np.argmax(norms)),
        "norm_1": float(norms[1]) if norms.size > 1 else 1.0,
        "error_ratio": ratio,
        "iterations_to_ratio_2norm": t_ratio,
        "iterations_to_ratio_from_rho": t_rho,
        "P_norm_bound_factor": math.sqrt(cond),
        "norms_first": norms[:50],
    }


def _sqrtm_spd(K: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (K + K.T))
    return (V * np.sqrt(w)) @ V.T


def inverse_lambda_certificate(Lam: np.ndarray, K: np.ndarray) -> dict:
    n = K.shape[0]
    A = np.eye(n) - Lam @ K
    P = np.linalg.inv(Lam)
    lhs = A.T @ P @ A - P
    Kh = _sqrtm_spd(K)
    rhs = -Kh @ (2 * np.eye(n) - Kh @ Lam @ Kh) @ Kh
    mu = np.linalg.eigvals(Lam @ K).real
    Lh = _sqrtm_spd(Lam)
    p_norm = float(np.linalg.norm(np.linalg.inv(Lh) @ A @ Lh, 2))
    return {
        "identity_residual": float(np.max(np.abs(lhs - rhs))),
        "scale": float(np.max(np.abs(lhs))),
        "lhs_max_eig": float(np.max(np.linalg.eigvalsh(0.5 * (lhs + lhs.T)))),
        "lambda_K_eigenvalues": np.sort(mu),
        "certifies": bool(np.max(mu) < 2 and np.min(mu) > 0),
        "P_norm_contraction": p_norm,
        "applies": bool(np.allclose(Lam, Lam.T) and np.min(np.linalg.eigvalsh(Lam)) > 0),
    }


def common_lyapunov(Lam: np.ndarray, samples: list[np.ndarray]) -> dict:
    Lh = _sqrtm_spd(Lam)
    worst = max(float(np.max(np.linalg.eigvalsh(Lh @ K @ Lh))) for K in samples)
    low = min(float(np.min(np.linalg.eigvalsh(Lh @ K @ Lh))) for K in samples)
    return {
        "P": "Lambda^-1",
        "max_eig_Lambda_K_over_set": worst,
        "min_eig_Lambda_K_over_set": low,
        "common_lyapunov": bool(worst < 2 and low > 0),
        "worst_P_norm_contraction": max(abs(1 - worst), abs(1 - low)),
        "samples": len(samples),
    }


def position_response(robot: RobotImpedance, human: HumanArm):
    """Robot position per unit lateral reference, (num, den): (K_v s + K_p) Zd / (R Zd + Zn)."""
    Zn, Zd = human.impedance()
    R = np.array([robot.mass_kg, robot.damping_Ns_per_m, robot.stiffness_N_per_m])
    num = np.polymul([robot.damping_Ns_per_m, robot.stiffness_N_per_m], Zd)
    den = np.polyadd(np.polymul(R, Zd), Zn)
    return num, den


def lifted_map(
    robot: RobotImpedance,
    human: HumanArm,
    lam: float,
    K_h: float,
    x_spacing_m: float,
    n_waypoints: int,
    speed_m_per_s: float,
    step_s: float = 0.001,
) -> dict:
    """G and the spectral radius of I - lambda K_h G (see the module docstring).

    G[n, j]: the robot's lateral position when the reference arrives at waypoint n, per unit
    lateral change of waypoint j, through the constant-speed planner (a piecewise-linear
    reference, one segment per x spacing at the set speed) and the robot-human loop, normalised
    to its static gain (G = I for an ideal robot)."""
    num, den = position_response(robot, human)
    g0 = float(np.polyval(num, 0.0) / np.polyval(den, 0.0))
    seg = x_spacing_m / speed_m_per_s
    pre = 5.0  # the robot rests at W_0 before the iteration starts (5 s of settling)
    t_arr = pre + np.arange(n_waypoints) * seg
    t = np.arange(0.0, t_arr[-1] + step_s / 2, step_s)
    b, a, _ = signal.cont2discrete((num / g0, den), step_s, method="foh")
    G = np.zeros((n_waypoints, n_waypoints))
    idx = np.clip(np.round(t_arr / step_s).astype(int), 0, t.size - 1)
    for j in range(n_waypoints):  # unit lateral change of waypoint j: a hat of the planned reference
        r = np.interp(t, t_arr, np.eye(n_waypoints)[j])
        y = signal.lfilter(np.ravel(b), a, r)
        G[:, j] = y[idx]
    A = np.eye(n_waypoints) - lam * K_h * G
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    return {
        "G": G,
        "G_diagonal_min": float(np.min(np.diag(G))),
        "G_offdiagonal_max": float(np.max(np.abs(G - np.diag(np.diag(G))))),
        "spectral_radius_lifted": rho,
        "spectral_radius_independent": abs(1 - lam * K_h),
        "norm_lifted": float(np.linalg.norm(A, 2)),
        "segment_time_s": seg,
        "n_waypoints": n_waypoints,
    }


def adam_step_bound(alpha: float, beta1: float, beta2: float, updates_per_iteration: int, rho: float) -> dict:
    per = alpha * (1 - beta1) / math.sqrt(1 - beta2) if (1 - beta1) > math.sqrt(1 - beta2) else alpha
    B = per * updates_per_iteration
    return {
        "per_update_m": per,
        "updates_per_iteration": updates_per_iteration,
        "per_iteration_m": B,
        "ilc_contraction": rho,
        "bounded": bool(rho < 1),
        "ultimate_bound_m": (B / (1 - rho)) if rho < 1 else math.inf,
    }


def passivity(
    robot: RobotImpedance,
    mode: str,
    sensor_delay_s: float,
    sensor_rate_Hz: float,
    robot_delay_s: float = 0.0,
    w_max: float | None = None,
) -> dict:
    """Re Y(j w), Y = V/F_h = j w (1 - S) / (R_d), S = e^{-j w tau} sinc hold (tracking), R_d with
    the impedance force delayed by ``robot_delay_s``; the bands (rad/s) where Re Y < 0."""
    w_max = w_max or math.pi * 1000.0
    w = np.logspace(-1, math.log10(w_max), 4000)
    s = 1j * w
    H, kp, kv = robot.mass_kg, robot.stiffness_N_per_m, robot.damping_Ns_per_m
    Rd = H * s**2 + (kv * s + kp) * np.exp(-s * robot_delay_s)
    if mode == "tracking":
        Ts = 1.0 / sensor_rate_Hz
        hold = (1 - np.exp(-s * Ts)) / (s * Ts)
        S = np.exp(-s * sensor_delay_s) * hold
    else:
        S = 0.0
    Y = s * (1 - S) / Rd
    neg = Y.real < 0
    bands = []
    i = 0
    while i < w.size:
        if neg[i]:
            j = i
            while j + 1 < w.size and neg[j + 1]:
                j += 1
            bands.append((float(w[i]), float(w[j])))
            i = j + 1
        else:
            i += 1
    return {
        "mode": mode,
        "robot_delay_s": robot_delay_s,
        "passive": not bands,
        "negative_bands_rad_s": bands,
        "min_real_part": float(np.min(Y.real)),
        "w_at_min_rad_s": float(w[np.argmin(Y.real)]),
    }


def arrival_forces(
    robot: RobotImpedance, human: HumanArm, waypoints: np.ndarray, path, speed_m_per_s: float, step_s: float = 0.001
) -> np.ndarray:
    """Lateral (y) human force at the arrival at each waypoint, from the linear robot-human model driven
    the way the co-simulation drives it: the constant-speed planner's reference (position and velocity,
    along each 3-D segment at the set speed) and the follow-mode human's voluntary point
    y_v = y_d(x_r), v_v = y_d'(x_r) v_x (a contact-model human: hand on arm and contact
    spring-dampers; a massless spring: F = k (y_v - X)). The dynamic force includes the dampers'
    share, which the static K_h of Eq. 12 leaves out."""
    W = np.asarray(waypoints, dtype=float)
    H, kp, kv = robot.mass_kg, robot.stiffness_N_per_m, robot.damping_Ns_per_m
    ts = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1) / speed_m_per_s)])
    t = np.arange(0.0, ts[-1] + step_s / 2, step_s)
    xr, yr = np.interp(t, ts, W[:, 0]), np.interp(t, ts, W[:, 1])
    seg = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(W) - 2)
    dt = np.maximum(ts[seg + 1] - ts[seg], 1e-12)
    vr, vx = (W[seg + 1, 1] - W[seg, 1]) / dt, (W[seg + 1, 0] - W[seg, 0]) / dt
    eps = 1e-6
    yv = path.y(xr)
    vv = (path.y(xr + eps) - path.y(xr - eps)) / (2 * eps) * vx
    if human.rigid and human.mass_kg == 0.0:  # spring(-damper) between the voluntary point and the robot
        k, d = human.stiffness_N_per_m, human.damping_Ns_per_m
        A = np.array([[0.0, 1.0], [-(kp + k) / H, -(kv + d) / H]])
        B = np.array([[0.0, 0.0, 0.0, 0.0], [kp / H, kv / H, k / H, d / H]])
        C = np.array([[-k, -d]])
        Dm = np.array([[0.0, 0.0, k, d]])
        x = np.array([W[0, 1], 0.0])
    elif not human.rigid:
        m, k, d = human.mass_kg, human.stiffness_N_per_m, human.damping_Ns_per_m
        kc, dc = human.contact_stiffness_N_per_m, human.contact_damping_Ns_per_m
        A = np.array(
            [
                [0, 1, 0, 0],
                [-(kp + kc) / H, -(kv + dc) / H, kc / H, dc / H],
                [0, 0, 0, 1],
                [kc / m, dc / m, -(k + kc) / m, -(d + dc) / m],
            ],
            dtype=float,
        )
        B = np.array([[0, 0, 0, 0], [kp / H, kv / H, 0, 0], [0, 0, 0, 0], [0, 0, k / m, d / m]], dtype=float)
        C = np.array([[-kc, -dc, kc, dc]])
        Dm = np.zeros((1, 4))
        x = np.array([W[0, 1], 0.0, W[0, 1], 0.0])
    else:
        raise ValueError("arrival_forces needs a contact-model or a massless human")
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, Dm), step_s, method="zoh")
    U = np.column_stack([yr, vr, yv, vv])
    idx = set(np.clip(np.round(ts / step_s).astype(int), 0, t.size - 1).tolist())
    F = {}
    for k_ in range(t.size):
        if k_ in idx:
            F[k_] = float(Cd[0] @ x + Dd[0] @ U[k_])
        x = Ad @ x + Bd @ U[k_]
    return np.array([F[i] for i in np.clip(np.round(ts / step_s).astype(int), 0, t.size - 1)])
