"""A common quadratic Lyapunov function for the ILC map A(K) = I - Lambda K (Eq. 12) with K_h
varying from iteration to iteration within a set, found by an LMI solved with CasADi.

Problem (a generalised-eigenvalue LMI): find P = P^T > 0 and the smallest gamma with

    A_i^T P A_i <= gamma^2 P      for every vertex A_i = I - Lambda K_i of the set,

normalised by trace(P) = n. Then ||E_(t+1)||_P <= gamma ||E_t||_P for every sequence K_t in the
convex hull of the K_i (the constraint, written as the Schur complement
[[gamma^2 P, A^T P], [P A, P]] >= 0, is linear in A, and A is affine in K, so the vertices
suffice), and gamma < 1 is the verdict "converges for any sequence in the set"; gamma is the
decay rate it certifies. A_i^T P A_i - P < 0 for every i iff such a P exists with gamma < 1.

Formulation (why it is correct): CasADi ships no SDP solver, so the LMI is solved in its
equivalent norm form with nlpsol("ipopt"): for P = L L^T (L lower triangular with a positive
diagonal exp(theta), L_00 = 1 fixing the scale the LMI leaves free), A^T P A <= gamma^2 P iff
the largest eigenvalue of S = M^T M, M = L^T A L^-T, is <= gamma^2. That eigenvalue is expressed
smoothly by its Schatten upper bound (trace S^p)^(1/p) >= lambda_max(S) (p = 4, 16, 64, each
stage warm-started from the last); minimise t subject to (trace S_i^p)^(1/p) <= t^2 for every
vertex. P > 0 holds by construction. Because the smooth expression bounds the eigenvalue from
above, every point ipopt returns is a valid certificate; the result is checked again with numpy
(eigenvalues of A_i^T P A_i - P and of P, and the exact rate max_i ||M_i||_2 reported as
``decay_rate``). The problem is non-convex in L, so not finding gamma < 1 is not by itself a
proof that no P exists; the lower bound max_i rho(A_i) <= gamma is (a common P needs every vertex
to be Schur), and ``proven_infeasible`` says when that bound is >= 1. The start is
P = Lambda^-1 when Lambda is SPD (the certificate of :func:`.proof.common_lyapunov`), else I; the
numpy-checked result is never worse than the start.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np


def vertex_maps(Lam: np.ndarray, vertices: list[np.ndarray]) -> list[np.ndarray]:
    """A_i = I - Lambda K_i."""
    n = Lam.shape[0]
    return [np.eye(n) - Lam @ K for K in vertices]


def check_certificate(P: np.ndarray, A_list: list[np.ndarray]) -> dict:
    """numpy check: min eig P, max over i of the largest eigenvalue of A_i^T P A_i - P, and the
    decay rate max_i ||P^(1/2) A_i P^(-1/2)||_2 that P certifies."""
    Ps = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(Ps)
    if w[0] <= 0:
        return {"P_min_eig": float(w[0]), "max_eig_ATPA_minus_P": math.inf, "decay_rate": math.inf}
    Ph = (V * np.sqrt(w)) @ V.T
    Phi = (V / np.sqrt(w)) @ V.T
    lhs = max(float(np.max(np.linalg.eigvalsh(0.5 * ((A.T @ Ps @ A - Ps) + (A.T @ Ps @ A - Ps).T)))) for A in A_list)
    rate = max(float(np.linalg.norm(Ph @ A @ Phi, 2)) for A in A_list)
    return {"P_min_eig": float(w[0]), "max_eig_ATPA_minus_P": lhs, "decay_rate": rate}


def _solve_norm_form(A_list: list[np.ndarray], P0: np.ndarray, scale: float) -> tuple[np.ndarray, str]:
    n = A_list[0].shape[0]
    L0 = np.linalg.cholesky(0.5 * (P0 + P0.T))
    L0 = L0 / L0[0, 0]
    th = ca.SX.sym("theta", n - 1)
    off = ca.SX.sym("l", n * (n - 1) // 2)
    t = ca.SX.sym("t")
    L = ca.SX.zeros(n, n)
    k = 0
    for i in range(n):
        L[i, i] = 1.0 if i == 0 else ca.exp(th[i - 1])
        for j in range(i):
            L[i, j] = off[k]
            k += 1
    LinvT = ca.inv(L).T
    cons = []
    for A in A_list:
        M = L.T @ ca.DM(A) @ LinvT
        S = (M.T @ M) / scale
        cons.append(S)
    x = ca.vertcat(th, off, t)
    xk = np.concatenate([np.log(np.diag(L0)[1:]), [L0[i, j] for i in range(n) for j in range(i)], [1.0]])
    status = ""
    for p in (4, 16, 64):
        g = []
        for S in cons:
            Sp = S
            q = 1
            while q < p:
                Sp = Sp @ Sp
                q *= 2
            g.append(ca.trace(Sp) ** (1.0 / p) - t**2)
        solver = ca.nlpsol(
            f"cl_lmi_{p}",
            "ipopt",
            {"x": x, "f": t, "g": ca.vertcat(*g)},
            {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10, "ipopt.max_iter": 200},
        )
        sol = solver(x0=xk, ubg=0.0, lbx=np.concatenate([-50 * np.ones(x.numel() - 1), [0.0]]))
        status = solver.stats()["return_status"]
        if solver.stats()["success"]:
            xk = np.asarray(sol["x"]).ravel()
    Ln = np.eye(n)
    k = 0
    for i in range(n):
        if i:
            Ln[i, i] = math.exp(xk[i - 1])
        for j in range(i):
            Ln[i, j] = xk[n - 1 + k]
            k += 1
    return Ln @ Ln.T, status


def common_lyapunov_lmi(Lam: np.ndarray, vertices: list[np.ndarray], exact_hull: bool = True) -> dict:
    """Smallest certified decay gamma and its P over the vertex maps (module docstring).

    ``exact_hull=False``: the vertices span a polytope around the set (conservative), so a vertex
    with rho >= 1 proves nothing about the set itself."""
    Lam = np.asarray(Lam, dtype=float)
    A_list = vertex_maps(Lam, [np.asarray(K, dtype=float) for K in vertices])
    n = Lam.shape[0]
    rho_max = max(float(np.max(np.abs(np.linalg.eigvals(A)))) for A in A_list)
    sym_pd = np.allclose(Lam, Lam.T) and np.min(np.linalg.eigvalsh(0.5 * (Lam + Lam.T))) > 0
    P0 = np.linalg.inv(Lam) if sym_pd else np.eye(n)
    P0 = 0.5 * (P0 + P0.T) / P0[0, 0]
    start = check_certificate(P0, A_list)
    scale = max(start["decay_rate"] ** 2, 1e-12)
    Pn, status = _solve_norm_form(A_list, P0, scale)
    Pn = Pn * n / np.trace(Pn)
    chk = check_certificate(Pn, A_list)
    if not (chk["P_min_eig"] > 0 and chk["decay_rate"] <= start["decay_rate"]):
        Pn, chk = P0 * n / np.trace(P0), start  # keep the start's (valid) certificate
    gamma = chk["decay_rate"]
    feasible = bool(gamma < 1.0 and chk["max_eig_ATPA_minus_P"] < 0 and chk["P_min_eig"] > 0)
    return {
        "P": Pn,
        "decay_rate": gamma,
        "feasible": feasible,
        "verdict": (
            "converges for any sequence in the set"
            if feasible
            else (
                "infeasible: no common P (a vertex map has spectral radius >= 1)"
                if rho_max >= 1.0 and exact_hull
                else "no common P found (not a proof of its absence)"
            )
        ),
        "proven_infeasible": bool(rho_max >= 1.0 and exact_hull),
        "decay_lower_bound": rho_max,
        "max_eig_ATPA_minus_P": chk["max_eig_ATPA_minus_P"],
        "P_min_eig": chk["P_min_eig"],
        "vertices": len(A_list),
        "solver": "casadi nlpsol ipopt (Schatten-p form, p = 4, 16, 64)",
        "solver_status": status,
    }
