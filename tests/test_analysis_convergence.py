"""Robust convergence, iteration counts, dead zone and noise floor of the waypoint ILC."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wpl_mbd.analysis import convergence as cv
from wpl_mbd.analysis.report import check_convergence
from wpl_mbd.errors import ConfigError

# ---------------------------------------------------------------------------- interval K_h


@pytest.mark.parametrize("k_lo,k_hi", [(5.0, 20.0), (10.0, 10.0), (2.0, 300.0)])
def test_robust_lambda_range_interval(k_lo, k_hi):
    lo, hi = cv.robust_lambda_range((k_lo, k_hi))
    assert lo == 0.0 and hi == pytest.approx(2.0 / k_hi)
    ks = np.linspace(k_lo, k_hi, 101)
    assert np.all(np.abs(1 - 0.999 * hi * ks) < 1)  # just inside: all converge
    assert np.any(np.abs(1 - 1.001 * hi * ks) >= 1)  # just outside: k_hi diverges


@pytest.mark.parametrize("lam", [0.005, 0.015, 0.05, 0.08, 0.099, 0.15])
def test_worst_case_interval_nlpsol_equals_grid_and_closed_form(lam):
    k_lo, k_hi = 5.0, 20.0
    wc = cv.worst_case_contraction(lam, cv.KhInterval(k_lo, k_hi))
    closed = max(abs(1 - lam * k_lo), abs(1 - lam * k_hi))
    grid = max(abs(1 - lam * k) for k in np.linspace(k_lo, k_hi, 1001))
    assert wc.rho_nlpsol == pytest.approx(closed, abs=1e-7)
    assert wc.rho_grid == pytest.approx(grid, abs=1e-12)
    assert wc.rho_closed_form == pytest.approx(closed, abs=1e-15)
    assert wc.converges_for_all == (closed < 1)


def test_optimal_lambda_interval():
    k_lo, k_hi = 5.0, 20.0
    lam_opt, rho_opt = cv.optimal_lambda((k_lo, k_hi))
    assert lam_opt == pytest.approx(2 / (k_lo + k_hi))
    assert rho_opt == pytest.approx((k_hi - k_lo) / (k_hi + k_lo))
    lams = np.linspace(1e-4, 2 / k_hi, 4001)
    worst = np.maximum(np.abs(1 - lams * k_lo), np.abs(1 - lams * k_hi))
    assert lams[np.argmin(worst)] == pytest.approx(lam_opt, abs=1e-4)
    assert worst.min() == pytest.approx(rho_opt, abs=1e-4)


def test_interval_validation():
    with pytest.raises(ConfigError):
        cv.KhInterval(20.0, 5.0)
    with pytest.raises(ConfigError):
        cv.KhInterval(0.0, 5.0)


# ---------------------------------------------------------------------------- matrix sets


def test_box_set_eigen_bounds_and_worst_case():
    S = cv.StiffnessSet.entrywise([[10.0, 3.0], [3.0, 8.0]], [[2.0, 1.0], [1.0, 2.0]])
    lo, hi = cv.eigen_bounds(S)
    # brute force over a fine grid of the box
    axis = np.linspace(-1, 1, 9)
    eigs = [np.linalg.eigvalsh(S.matrix([a, b, c])) for a in axis for b in axis for c in axis]
    assert lo == pytest.approx(min(e[0] for e in eigs), abs=1e-12)
    assert hi == pytest.approx(max(e[-1] for e in eigs), abs=1e-12)
    lo_n, hi_n = cv.eigen_bounds(S, method="nlpsol")
    assert (lo_n, hi_n) == pytest.approx((lo, hi), abs=1e-6)
    assert cv.robust_lambda_range(S)[1] == pytest.approx(2 / hi)
    for lam in (0.02, 0.1, 0.15):
        wc = cv.worst_case_contraction(lam, S)
        brute = max(max(abs(1 - lam * e[0]), abs(1 - lam * e[-1])) for e in eigs)
        assert wc.rho_nlpsol == pytest.approx(brute, abs=1e-6)
        assert wc.rho_grid == pytest.approx(brute, abs=1e-12)
        assert wc.rho_closed_form == pytest.approx(brute, abs=1e-12)


def test_ball_set_worst_case_nlpsol_vs_grid():
    S = cv.StiffnessSet.ellipsoid([[10.0, 3.0], [3.0, 8.0]], np.diag([0.25, 1.0, 0.25]))
    # every member satisfies the ellipsoid inequality with W
    d = np.array([0.6, -0.5, 0.4])
    d /= np.linalg.norm(d)
    Kd = S.matrix(d) - np.array(S.K0)
    sv = np.array([Kd[0, 0], Kd[0, 1], Kd[1, 1]])
    assert sv @ np.diag([0.25, 1.0, 0.25]) @ sv == pytest.approx(1.0)
    wc = cv.worst_case_contraction(0.1, S)
    assert wc.rho_nlpsol >= wc.rho_grid - 1e-9  # optimum beats any grid point
    assert wc.rho_nlpsol == pytest.approx(wc.rho_grid, abs=5e-3)
    assert wc.rho_nlpsol == pytest.approx(wc.rho_closed_form, abs=1e-6)
    # random feasible samples never exceed it
    rng = np.random.default_rng(3)
    for _ in range(300):
        z = rng.normal(size=3)
        z *= rng.uniform() ** (1 / 3) / np.linalg.norm(z)
        assert cv.contraction(0.1, S.matrix(z)) <= wc.rho + 1e-9


def test_non_spd_set_rejected():
    S = cv.StiffnessSet.entrywise([[1.0, 0.0], [0.0, 1.0]], 2.0)
    with pytest.raises(ConfigError):
        cv.eigen_bounds(S)


# ---------------------------------------------------------------------------- iterations


def test_iterations_to_ratio():
    rho, ratio = 0.85, 0.05
    t = 0
    while rho**t > ratio:
        t += 1
    assert cv.iterations_to_ratio(rho, ratio) == t == 19
    assert cv.iterations_to_ratio(1.0, 0.05) == math.inf
    assert cv.iterations_to_ratio(1.3, 0.05) == math.inf
    assert cv.iterations_to_ratio(0.0, 0.05) == 1
    assert cv.iterations_to_ratio(0.5, 0.25) == 2


def test_check_convergence_paper_defaults_and_divergence():
    ok, rho, msg = check_convergence(0.015, 10.0)
    assert ok and rho == pytest.approx(0.85) and "converges" in msg and "0.2" in msg
    ok, rho, msg = check_convergence(0.25, 10.0)
    assert not ok and rho == pytest.approx(1.5) and "DOES NOT CONVERGE" in msg
    ok, rho, _ = check_convergence([0.1, 0.01], [[10.0, 6.0], [6.0, 10.0]])
    assert ok and rho == pytest.approx(
        max(abs(np.linalg.eigvals(np.eye(2) - np.diag([0.1, 0.01]) @ [[10, 6], [6, 10]])))
    )


# ---------------------------------------------------------------------------- dead zone


@pytest.mark.parametrize("lam", [0.015, 0.06])
def test_dead_zone_residual_band(lam):
    K, f_tau = 10.0, 1.0
    dz = cv.dead_zone_residual(f_tau, K)
    assert dz.residual_band_m[0] == pytest.approx(f_tau / K) and dz.residual_norm_m == pytest.approx(f_tau / K)
    assert dz.residual_without_dead_zone_m == 0.0
    # independent simulation of the gated update: moves only while |F| > f_tau
    E = 0.2
    for _ in range(500):
        F = -K * E
        if abs(F) > f_tau:
            E = E + lam * F
    assert abs(E) <= f_tau / K
    assert abs(E) >= (1 - lam * K) * f_tau / K - 1e-12  # monotone (lam K < 1): stops at the edge
    # library simulation agrees; without dead zone the ILC converges to 0
    sim = cv.simulate_ilc(lam, K, 0.2, 500, f_tau=f_tau)
    assert sim[-1, 0] == pytest.approx(E)
    assert abs(cv.simulate_ilc(lam, K, 0.2, 500)[-1, 0]) < 1e-10


def test_dead_zone_matrix():
    K = np.array([[10.0, 3.0], [3.0, 8.0]])
    dz = cv.dead_zone_residual(1.0, K)
    assert dz.residual_norm_m == pytest.approx(1.0 / np.linalg.eigvalsh(K)[0])
    # every E with ||K E|| <= f_tau lies inside the per-axis band
    rng = np.random.default_rng(0)
    F = rng.normal(size=(2000, 2))
    F /= np.linalg.norm(F, axis=1, keepdims=True)
    E = np.linalg.solve(K, F.T).T
    assert np.all(np.abs(E) <= dz.residual_band_m + 1e-12)
    assert np.allclose(np.abs(E).max(axis=0), dz.residual_band_m, rtol=1e-3)


# ---------------------------------------------------------------------------- noise floor


@pytest.mark.parametrize("lam,K,M", [(0.015, 10.0, 1), (0.15, 10.0, 1), (0.015, 10.0, 4)])
def test_noise_floor_closed_form_vs_monte_carlo(lam, K, M):
    sigma = 0.1
    nf = cv.noise_floor(lam, K, sigma, samples_per_waypoint=M)
    closed = lam * sigma**2 / (M * K * (2 - lam * K))
    assert nf.closed_form_variance_m2 == pytest.approx(closed)
    assert nf.covariance_m2[0, 0] == pytest.approx(closed, rel=1e-10)
    assert closed == pytest.approx(lam**2 * sigma**2 / M / (1 - (1 - lam * K) ** 2))
    rng = np.random.default_rng(2024)
    chains, burn = 20000, 400
    E = np.zeros(chains)
    samples = []
    for t in range(burn + 40):
        n = rng.normal(scale=sigma, size=(M, chains)).mean(axis=0)  # average of M samples
        E = (1 - lam * K) * E + lam * n
        if t >= burn and (t - burn) % 10 == 0:
            samples.append(E.copy())
    var_mc = np.var(np.concatenate(samples))
    assert var_mc == pytest.approx(closed, rel=0.04)


def test_noise_floor_matrix_diagonal_and_coupled():
    sigma = 0.2
    Lam = np.diag([0.015, 0.03])
    K = np.diag([10.0, 25.0])
    nf = cv.noise_floor(Lam, K, sigma, samples_per_waypoint=2)
    per_axis = [lam * sigma**2 / (2 * k * (2 - lam * k)) for lam, k in [(0.015, 10.0), (0.03, 25.0)]]
    np.testing.assert_allclose(np.diag(nf.covariance_m2), per_axis, rtol=1e-10)
    assert nf.covariance_m2[0, 1] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(nf.std_m, np.sqrt(per_axis))
    # coupled K, scalar lambda: Lyapunov covariance vs Monte Carlo
    Kc = np.array([[20.0, 8.0], [8.0, 15.0]])
    lam = 0.02
    nfc = cv.noise_floor(lam, Kc, sigma)
    A = np.eye(2) - lam * Kc
    rng = np.random.default_rng(99)
    E = np.zeros((2, 20000))
    acc = []
    for t in range(300):
        E = A @ E + lam * rng.normal(scale=sigma, size=E.shape)
        if t >= 200 and t % 10 == 0:
            acc.append(E.copy())
    C = np.cov(np.hstack(acc))
    np.testing.assert_allclose(C, nfc.covariance_m2, rtol=0.05, atol=0.05 * nfc.covariance_m2.max())


def test_noise_floor_diverging_is_infinite():
    nf = cv.noise_floor(0.25, 10.0, 0.1)
    assert math.isinf(nf.rms_norm_m)
