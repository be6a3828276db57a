"""The proof beyond the scalar case: Lambda^-1 certificate, transient growth, lifted map, Adam, passivity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wpl_mbd.analysis import margins as mg
from wpl_mbd.analysis import proof as pf


def _spd(rng, n, scale):
    M = rng.standard_normal((n, n))
    return scale * (M @ M.T + n * np.eye(n)) / n


def test_inverse_lambda_identity_and_its_definiteness():
    rng = np.random.default_rng(3)
    for n in (2, 3, 5):
        K = _spd(rng, n, 100.0)
        Lam = np.diag(rng.uniform(0.5, 1.5, n)) / np.max(np.linalg.eigvalsh(K))  # eig(Lam K) < 2
        c = pf.inverse_lambda_certificate(Lam, K)
        assert c["identity_residual"] <= 1e-10 * c["scale"]
        assert c["certifies"] and c["lhs_max_eig"] < 0
        # contraction in the Lambda^-1 norm equals max |1 - mu(Lambda K)|
        assert c["P_norm_contraction"] == pytest.approx(np.max(np.abs(1 - c["lambda_K_eigenvalues"])), rel=1e-9)
        bad = pf.inverse_lambda_certificate(2.5 / np.max(c["lambda_K_eigenvalues"]) * Lam, K)  # largest mu = 2.5
        assert not bad["certifies"] and bad["lhs_max_eig"] > 0


def test_transient_growth_against_the_eigendecomposition():
    Lam = np.diag([1.0, 0.01])
    K = np.array([[1.0, 9.0], [9.0, 100.0]])  # SPD; Lambda K is far from normal
    tg = pf.transient_growth(Lam, K, 0.05)
    # A^t = Lam^(1/2) V diag((1 - mu)^t) V^T Lam^(-1/2), Lam^(1/2) K Lam^(1/2) = V diag(mu) V^T
    Lh = np.sqrt(Lam)
    mu, V = np.linalg.eigh(Lh @ K @ Lh)
    norms = [np.linalg.norm(Lh @ V @ np.diag((1 - mu) ** t) @ V.T @ np.linalg.inv(Lh), 2) for t in range(200)]
    assert tg["spectral_radius"] == pytest.approx(np.max(np.abs(1 - mu)))
    assert tg["sup_norm"] == pytest.approx(max(norms), rel=1e-9) and tg["sup_norm"] > 1.0
    last_above = max(t for t, v in enumerate(norms) if v > 0.05)
    assert tg["iterations_to_ratio_2norm"] == last_above + 1
    # monotone in the Lambda^-1 norm: factor sqrt(cond Lambda) = 10 bounds the 2-norm transient
    assert tg["P_norm_bound_factor"] == pytest.approx(10.0)
    assert all(v <= 10.0 * tg["spectral_radius"] ** t + 1e-12 for t, v in enumerate(norms))


def test_transient_growth_of_a_divergent_map_is_unbounded_without_overflow():
    import warnings

    Lam, K = np.eye(2), np.diag([3.0, 0.5])  # I - Lambda K = diag(-2, 0.5): rho = 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow or invalid-value warning on the way
        tg = pf.transient_growth(Lam, K, 0.05)
    assert tg["spectral_radius"] == pytest.approx(2.0)
    assert tg["sup_norm"] == np.inf and tg["iterations_to_ratio_2norm"] is None
    # the powers were followed while finite: ||A^t||_2 = 2^t, and 2^t > 1e150 first at t = 499
    assert tg["norms_first"][:50] == pytest.approx([2.0**t for t in range(50)])
    assert tg["sup_at_iteration"] == 499


def test_common_lyapunov_over_a_stiffness_interval():
    Lam = 0.005 * np.eye(1)
    ok = pf.common_lyapunov(Lam, [np.array([[k]]) for k in (100.0, 250.0, 390.0)])
    assert ok["common_lyapunov"] and ok["max_eig_Lambda_K_over_set"] == pytest.approx(1.95)
    assert not pf.common_lyapunov(Lam, [np.array([[k]]) for k in (100.0, 400.0)])["common_lyapunov"]


def test_lifted_map_of_a_fast_robot_is_the_independent_waypoint_map():
    fast = mg.RobotImpedance(1e-3, 1e6, 2e3)  # ~30 kHz bandwidth: follows the planned path exactly
    lm = pf.lifted_map(fast, mg.HumanArm(0.0, 0.0, 200.0), 0.005, 133.0, 0.014, 11, 0.0175)
    assert lm["spectral_radius_lifted"] == pytest.approx(abs(1 - 0.005 * 133.0), abs=1e-3)
    assert lm["G_offdiagonal_max"] < 1e-3
    slow = pf.lifted_map(
        mg.RobotImpedance(1.0, 50.0, 10.0), mg.HumanArm(0.0, 0.0, 200.0), 0.005, 133.0, 0.014, 11, 0.0175
    )
    assert slow["G_offdiagonal_max"] > 0.05  # a slow robot couples neighbouring waypoints


def test_adam_step_bound_by_hand():
    b = pf.adam_step_bound(0.015, 0.9, 0.999, 100, 1 / 3)
    assert b["per_update_m"] == pytest.approx(0.015 * 0.1 / math.sqrt(0.001))
    assert b["per_iteration_m"] == pytest.approx(100 * 0.015 * 0.1 / math.sqrt(0.001))
    assert b["bounded"] and b["ultimate_bound_m"] == pytest.approx(b["per_iteration_m"] * 1.5)
    assert pf.adam_step_bound(0.015, 0.99, 0.999, 1, 0.5)["per_update_m"] == 0.015  # (1 - b1) < sqrt(1 - b2)


def test_passivity_of_the_admittance_the_human_feels():
    robot = mg.RobotImpedance(1.0, 500.0, 60.0)
    assert pf.passivity(robot, "compliant", 0.01, 100.0)["passive"]  # Re = K_v w^2 / |R|^2 > 0
    tr = pf.passivity(robot, "tracking", 0.01, 100.0)
    assert not tr["passive"]
    # by hand at w = 5 rad/s: Y = j w (1 - S) / R with S = e^{-j w 0.01} (1 - e^{-j w 0.01}) / (j w 0.01)
    w = 5.0
    s = 1j * w
    S = np.exp(-s * 0.01) * (1 - np.exp(-s * 0.01)) / (s * 0.01)
    Y = s * (1 - S) / (1.0 * s * s + 60.0 * s + 500.0)
    assert Y.real < 0 and any(a <= w <= b for a, b in tr["negative_bands_rad_s"])


def test_arrival_forces_tend_to_the_static_series_stiffness_when_the_planner_is_slow():
    from wpl_mbd.geometry import SinusoidPath

    path = SinusoidPath(0.18, 11.219973762820616, 0.0, 0.5, 0.0, 0.56, 0.0)
    robot = mg.RobotImpedance(0.5, 500.0, 60.0)
    human = mg.HumanArm(1.5, 20.0, 200.0, 2000.0, 50.0)
    x = np.linspace(0.0, 0.14, 6)
    W = np.column_stack([x, np.full(6, 0.5), np.zeros(6)])
    F = pf.arrival_forces(robot, human, W, path, 2e-4, 0.002)  # 0.14 m at 0.2 mm/s: quasi-static
    k_eff = 1.0 / (1 / 200.0 + 1 / 2000.0 + 1 / 500.0)
    assert F == pytest.approx(k_eff * (path.y(x) - 0.5), abs=0.02)
