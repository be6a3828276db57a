"""Symbolic ILC error map, the paper's Eq. 17 and its matrix generalisation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from wpl_mbd.analysis import ilc_symbolic as sym
from wpl_mbd.analysis.convergence import contraction
from wpl_mbd.errors import ConfigError

# ---------------------------------------------------------------------------- expansion helper


def test_expand_polynomial_cancels_like_terms_and_keeps_real_ones():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    assert sym.expand_polynomial((x + y) ** 2 - x * x - 2 * x * y - y * y, [x, y]) == {}
    assert sym.expand_polynomial(3 * x * y**2 - 1, [x, y]) == {(1, 2): 3.0, (0, 0): -1.0}
    # casadi.simplify alone does not cancel this, which is why the expansion exists
    assert not ca.simplify((x + y) ** 2 - x * x - 2 * x * y - y * y).is_zero()


def test_expand_polynomial_rejects_non_polynomials():
    x = ca.SX.sym("x")
    with pytest.raises(ConfigError):
        sym.expand_polynomial(ca.sin(x), [x])
    with pytest.raises(ConfigError):
        sym.expand_polynomial(1 / (1 + x), [x])


# ---------------------------------------------------------------------------- error map


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize(
    "stiffness,gain", [("scalar", "scalar"), ("matrix", "scalar"), ("matrix", "diagonal"), ("matrix", "full")]
)
def test_error_map_is_I_minus_lambda_K(n, stiffness, gain):
    emap = sym.derive_error_map(n, stiffness, gain)
    assert emap.affine_residual_zero and emap.matches_closed_form
    rng = np.random.default_rng(n)
    if stiffness == "scalar":
        K = 7.5
        Kmat = K * np.eye(n)
    else:
        B = rng.normal(size=(n, n))
        Kmat = B @ B.T + n * np.eye(n)
        K = Kmat
    if gain == "scalar":
        lam, Lmat = 0.02, 0.02 * np.eye(n)
    elif gain == "diagonal":
        lam = rng.uniform(0.01, 0.1, n)
        Lmat = np.diag(lam)
    else:
        lam = rng.uniform(0.0, 0.05, (n, n))
        Lmat = lam
    np.testing.assert_allclose(emap.evaluate(lam, K), np.eye(n) - Lmat @ Kmat, atol=1e-13)


# ---------------------------------------------------------------------------- Eq. 17


@pytest.mark.parametrize("n", [1, 2, 3])
def test_eq17_difference_simplifies_to_zero_scalar_Kh(n):
    chk = sym.verify_eq17(n)
    assert chk.identically_zero
    assert chk.nonzero_terms == {}
    assert chk.hessian_zero
    assert chk.numeric_max_abs < 1e-10


def test_eq17_scalar_built_independently_in_casadi_and_sympy():
    # independent construction, n = 1: Delta V = ((1 - lam k) E)^2 P - E^2 P vs lam k (lam k - 2) E^2 P
    lam, k, E, P = (ca.SX.sym(s) for s in ("lam", "k", "E", "P"))
    dV = ((1 - lam * k) * E) * P * ((1 - lam * k) * E) - E * P * E
    paper = (lam * k) * (lam * k - 2) * E * P * E
    assert sym.expand_polynomial(dV - paper, [lam, k, E, P]) == {}
    # second opinion from sympy (not used by the library)
    sp = pytest.importorskip("sympy")
    l_, k_, e_, p_ = sp.symbols("l k e p")
    assert sp.expand(((1 - l_ * k_) * e_) ** 2 * p_ - e_**2 * p_ - l_ * k_ * (l_ * k_ - 2) * e_**2 * p_) == 0


def test_paper_printed_middle_line_has_sign_typo():
    chk = sym.paper_eq17_printed_expansion_residual(1)
    assert not chk.identically_zero
    # variables (lambda, K_h, E, P): residual is -2 lambda^2 K_h^2 E^2 P = -2 K^2 E^T P E
    assert chk.nonzero_terms == {(2, 2, 2, 1): -2.0}


# ---------------------------------------------------------------------------- matrix case


def _random_spd(rng, n, lo=1.0, hi=60.0):
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return Q @ np.diag(rng.uniform(lo, hi, n)) @ Q.T


def test_spectral_radius_verdict_matches_simulation():
    rng = np.random.default_rng(1234)
    checked = {True: 0, False: 0}
    for trial in range(120):
        n = 2 + trial % 2
        K = _random_spd(rng, n)
        if trial % 3 == 0:
            Lam = np.diag(rng.uniform(0.001, 0.08, n))
        elif trial % 3 == 1:
            Lam = np.diag(rng.uniform(0.001, 0.05, n)) + rng.normal(scale=0.01, size=(n, n))
        else:
            Lam = rng.uniform(0.0, 0.08) * np.eye(n)
        res = sym.matrix_ilc_analysis(Lam, K)
        if abs(res.spectral_radius - 1.0) < 0.02:
            continue  # too slow to decide by simulation
        E = rng.normal(size=n)
        E0 = np.linalg.norm(E)
        A = np.eye(n) - Lam @ K
        for _ in range(3000):
            E = A @ E
            if np.linalg.norm(E) > 1e12 * E0:
                break
        decays = np.linalg.norm(E) < 1e-6 * E0
        grows = np.linalg.norm(E) > 1e3 * E0
        assert decays != grows, (res.spectral_radius, np.linalg.norm(E))
        assert res.converges == decays
        assert contraction(Lam, K) == pytest.approx(res.spectral_radius)
        if res.converges:
            # Lyapunov certificate: P SPD and Delta V = -E^T Q E (Q = I) for any E
            assert res.P_min_eig > 0
            e = rng.normal(size=n)
            assert sym.lyapunov_delta_V(A, res.P, e) == pytest.approx(-e @ e, rel=1e-9, abs=1e-12)
        else:
            assert res.P is None
        checked[bool(res.converges)] += 1
    assert checked[True] >= 10 and checked[False] >= 10


def test_non_commuting_counterexample():
    ce = sym.non_commuting_counterexample()
    Lam, K = np.diag([0.1, 0.01]), np.array([[10.0, 6.0], [6.0, 10.0]])
    np.testing.assert_allclose(ce.K_hat, Lam @ K)
    A = np.eye(2) - Lam @ K
    # converges (independent eigenvalue computation and simulation)
    assert max(abs(np.linalg.eigvals(A))) < 1 and ce.converges
    E = np.array([0.3, -1.0])
    for _ in range(500):
        E = A @ E
    assert np.linalg.norm(E) < 1e-10
    # paper's formula with P = I is negative definite (claims |E|^2 decreases for every E) ...
    assert ce.paper_form_max_eig < 0
    # ... but from E = e2 the true V = |E|^2 grows: |A e2|^2 = 0.6^2 + 0.9^2 = 1.17
    e2 = np.array([0.0, 1.0])
    assert ce.delta_V_true == pytest.approx(np.linalg.norm(A @ e2) ** 2 - 1.0) == pytest.approx(0.17)
    assert ce.delta_V_paper < 0
    assert abs(ce.residual) > 0.1
    assert sym.paper_formula_residual(ce.K_hat, np.eye(2)) > 0.1
    # the Lyapunov-based condition is right: A^T P A - P = -I exactly
    P = ce.P_lyapunov
    np.testing.assert_allclose(A.T @ P @ A - P, -np.eye(2), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    assert ce.delta_V_lyapunov == pytest.approx(-1.0)
    # P = Lambda^-1 repairs the paper's algebra for diagonal Lambda
    assert abs(ce.repaired_residual) < 1e-12


def test_commutator_identity_and_commuting_case():
    assert sym.commutator_identity_check(2).identically_zero
    assert sym.commutator_identity_check(3).identically_zero
    rng = np.random.default_rng(7)
    P = _random_spd(rng, 3, 0.5, 3.0)
    # K^ a polynomial in P commutes with P: paper's formula exact
    K_hat = 0.1 * P + 0.05 * P @ P
    assert sym.paper_formula_residual(K_hat, P) < 1e-12
    # scalar K^ (the paper's case) with any P
    assert sym.paper_formula_residual(0.3 * np.eye(3), P) < 1e-12
    # symmetric but non-commuting: defect equals E^T [K^, P](K^ - I) E
    K_hat = _random_spd(rng, 3, 0.1, 1.5)
    e = rng.normal(size=3)
    defect = e @ (K_hat @ P - P @ K_hat) @ (K_hat - np.eye(3)) @ e
    assert sym.paper_formula_residual(K_hat, P, e) == pytest.approx(defect, rel=1e-9, abs=1e-12)
    assert abs(defect) > 1e-6
