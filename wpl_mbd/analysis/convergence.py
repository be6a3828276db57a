"""Robust convergence of the waypoint ILC, and the two effects the paper's proof leaves out.

Model (paper Eq. 12-15, per waypoint): E_{t+1} = (I - Lambda K_h) E_t, E = W - W_tar.

Robust convergence with a scalar gain ``lambda``
    * Interval K_h in [k_lo, k_hi] (scalar, 0 < k_lo <= k_hi): |1 - lambda k| is convex in k, so the
      worst case is at an end point: rho_wc(lambda) = max(|1 - lambda k_lo|, |1 - lambda k_hi|).
      Robust region 0 < lambda < 2 / k_hi; optimal lambda* = 2 / (k_lo + k_hi) with
      rho* = (k_hi - k_lo) / (k_hi + k_lo).
    * Set of SPD stiffness matrices, :class:`StiffnessSet`, parametrised affinely as
      K(delta) = K0 + sum_i delta_i S_i (S_i symmetric) with either ``shape="box"``
      (|delta_i| <= 1: a polytope, e.g. independent bounds per stiffness entry) or
      ``shape="ball"`` (||delta||_2 <= 1: the ellipsoid {K : svec(K-K0)^T W svec(K-K0) <= 1},
      see :meth:`StiffnessSet.ellipsoid`). For symmetric K, rho(I - lambda K) =
      max(|1 - lambda mu_min(K)|, |1 - lambda mu_max(K)|), so the set enters only through
      mu_lo = min mu_min(K) and mu_hi = max mu_max(K) over the set, and the interval formulas hold
      with (k_lo, k_hi) -> (mu_lo, mu_hi). The worst case is computed three ways and reported:
      CasADi ``nlpsol`` (ipopt, multi-start) maximising (v^T (I - lambda K(delta)) v)^2 over the set
      and unit v; a grid over delta; and the closed form from (mu_lo, mu_hi).

Effects outside the proof
    (a) Dead zone (threshold f_tau). The paper's ILC (Eq. 12) uses every force sample, so without a
        dead zone it converges to E = 0. The threshold ||F|| > f_tau gates the *Adam* step (Eq. 6,
        Alg. 1); if an update law is gated the same way it stops as soon as
        ||K_h E|| <= f_tau, leaving a residual error band ||E|| <= f_tau / sigma_min(K_h)
        (= f_tau / K_h per axis for scalar K_h). :func:`dead_zone_residual` returns both cases.
    (b) Force-sensor noise n_t (white, std sigma per axis, averaged over M samples per waypoint):
        E_{t+1} = (1 - lambda K) E_t + lambda n_t. Stationary variance
        lambda^2 (sigma^2/M) / (1 - (1 - lambda K)^2) = lambda sigma^2 / (M K (2 - lambda K)) for
        scalars; for matrices the covariance X solves X = A X A^T + Lambda Sigma Lambda^T / M
        (``scipy.linalg.solve_discrete_lyapunov``). :func:`noise_floor`.

Iterations to a given error ratio r: ceil(log r / log rho). This is exact for scalar / symmetric
maps (2-norm); for non-normal A it is the asymptotic rate (transients can be larger).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from ..errors import ConfigError
from ..learning.ilc import ilc_contraction
from .ilc_symbolic import _as_matrix, spectral_radius

_WHERE = "<analysis>"

__all__ = [
    "DeadZoneResult",
    "KhInterval",
    "NoiseFloor",
    "StiffnessSet",
    "WorstCase",
    "contraction",
    "dead_zone_residual",
    "eigen_bounds",
    "iterations_to_ratio",
    "noise_floor",
    "optimal_lambda",
    "robust_lambda_range",
    "simulate_ilc",
    "stable_gain_scale_range",
    "worst_case_contraction",
    "worst_case_contraction_closed_form",
]

_IPOPT_OPTS: dict[str, bool | int | float | str] = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-12,
    "ipopt.max_iter": 200,
}


# --------------------------------------------------------------------------------------------
# Uncertainty sets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KhInterval:
    """Scalar human stiffness known only to lie in [k_lo, k_hi] N/m (0 < k_lo <= k_hi)."""

    k_lo: float
    k_hi: float

    def __post_init__(self) -> None:
        lo, hi = float(self.k_lo), float(self.k_hi)
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0.0 or hi < lo:
            raise ConfigError(_WHERE, "K_h_interval", (self.k_lo, self.k_hi), "0 < k_lo <= k_hi, finite, in N/m")
        object.__setattr__(self, "k_lo", lo)
        object.__setattr__(self, "k_hi", hi)


def _as_sym_tuple(M) -> tuple[tuple[float, ...], ...]:
    a = np.atleast_2d(np.asarray(M, dtype=float))
    return tuple(tuple(float(v) for v in row) for row in a)


@dataclass(frozen=True)
class StiffnessSet:
    """SPD stiffness matrices K(delta) = K0 + sum_i delta_i S_i, delta in the unit box or ball.

    ``K0`` and every ``S_i`` are symmetric n x n (stored as nested tuples so the dataclass is
    hashable; any array-like is accepted). ``shape`` is "box" (|delta_i| <= 1) or "ball"
    (||delta||_2 <= 1). Every member must be positive definite (checked by
    :func:`eigen_bounds`, which raises ConfigError otherwise).
    """

    K0: tuple
    directions: tuple
    shape: str = "box"

    def __post_init__(self) -> None:
        K0 = np.atleast_2d(np.asarray(self.K0, dtype=float))
        if K0.ndim != 2 or K0.shape[0] != K0.shape[1] or not np.allclose(K0, K0.T):
            raise ConfigError(_WHERE, "K0", K0.tolist(), "a symmetric square matrix")
        dirs = []
        for i, S in enumerate(self.directions):
            S = np.atleast_2d(np.asarray(S, dtype=float))
            if S.shape != K0.shape or not np.allclose(S, S.T):
                raise ConfigError(_WHERE, f"directions[{i}]", S.tolist(), f"a symmetric {K0.shape} matrix")
            dirs.append(_as_sym_tuple(S))
        if self.shape not in ("box", "ball"):
            raise ConfigError(_WHERE, "shape", self.shape, '"box" or "ball"')
        object.__setattr__(self, "K0", _as_sym_tuple(K0))
        object.__setattr__(self, "directions", tuple(dirs))

    # constructors ---------------------------------------------------------------------------
    @classmethod
    def entrywise(cls, K0, radius) -> StiffnessSet:
        """Box set: every entry K_ij = K_ji varies independently by +- radius_ij (scalar or
        matrix of radii; zero radii are skipped)."""
        K0 = np.atleast_2d(np.asarray(K0, dtype=float))
        n = K0.shape[0]
        R = np.broadcast_to(np.asarray(radius, dtype=float), (n, n))
        dirs = []
        for i in range(n):
            for j in range(i, n):
                if R[i, j] != 0.0:
                    S = np.zeros((n, n))
                    S[i, j] = S[j, i] = R[i, j]
                    dirs.append(S)
        return cls(K0=K0, directions=tuple(dirs), shape="box")

    @classmethod
    def ellipsoid(cls, K0, W) -> StiffnessSet:
        """Ball set equal to {K symmetric : svec(K-K0)^T W svec(K-K0) <= 1}.

        svec lists the upper triangle row by row, (0,0), (0,1), ..., (n-1,n-1), each off-diagonal
        pair once; W is SPD of size n(n+1)/2. delta = W^{1/2} svec(K - K0), so
        S_i = smat(W^{-1/2} e_i)."""
        K0 = np.atleast_2d(np.asarray(K0, dtype=float))
        n = K0.shape[0]
        m = n * (n + 1) // 2
        W = np.atleast_2d(np.asarray(W, dtype=float))
        if W.shape != (m, m):
            raise ConfigError(_WHERE, "W", W.shape, f"an SPD matrix of size {m} x {m}")
        Wih = np.real(scipy.linalg.sqrtm(np.linalg.inv(W)))
        idx = [(i, j) for i in range(n) for j in range(i, n)]
        dirs = []
        for c in range(m):
            S = np.zeros((n, n))
            for r, (i, j) in enumerate(idx):
                S[i, j] = S[j, i] = Wih[r, c]
            dirs.append(S)
        return cls(K0=K0, directions=tuple(dirs), shape="ball")

    # helpers ---------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.K0)

    @property
    def m(self) -> int:
        return len(self.directions)

    def K0_array(self) -> np.ndarray:
        return np.array(self.K0, dtype=float)

    def direction_arrays(self) -> list[np.ndarray]:
        return [np.array(S, dtype=float) for S in self.directions]

    def matrix(self, delta) -> np.ndarray:
        """K(delta)."""
        d = np.asarray(delta, dtype=float).reshape(-1)
        K = self.K0_array()
        for di, S in zip(d, self.direction_arrays()):
            K = K + di * S
        return K

    def vertices(self) -> Iterator[np.ndarray]:
        """The 2^m corners of the box (only for shape == "box")."""
        for signs in itertools.product((-1.0, 1.0), repeat=self.m):
            yield np.array(signs)

    def grid(self, points_per_dim: int = 11, max_points: int = 20000) -> np.ndarray:
        """Grid of delta values inside the set (box: includes the corners; ball: the cube grid
        restricted to the ball plus the grid points projected onto the sphere)."""
        m = self.m
        if m == 0:
            return np.zeros((1, 0))
        g = max(2, min(points_per_dim, int(math.floor(max_points ** (1.0 / m)))))
        axis = np.linspace(-1.0, 1.0, g)
        pts = np.array(list(itertools.product(axis, repeat=m)))
        if self.shape == "ball":
            r = np.linalg.norm(pts, axis=1)
            inside = pts[r <= 1.0 + 1e-12]
            nz = r > 1e-12
            sphere = pts[nz] / r[nz, None]
            pts = np.vstack([inside, sphere])
        return pts


Uncertainty = KhInterval | StiffnessSet | tuple | list


def _as_uncertainty(u: Uncertainty) -> KhInterval | StiffnessSet:
    if isinstance(u, (KhInterval, StiffnessSet)):
        return u
    if isinstance(u, (tuple, list)) and len(u) == 2 and all(np.ndim(v) == 0 for v in u):
        return KhInterval(float(u[0]), float(u[1]))
    raise ConfigError(_WHERE, "uncertainty", u, "a (k_lo, k_hi) interval, a KhInterval or a StiffnessSet")


def _check_lambda(lambda_) -> float:
    lam = float(lambda_)
    if not math.isfinite(lam) or lam <= 0.0:
        raise ConfigError(_WHERE, "lambda", lambda_, "a finite scalar learning rate > 0")
    return lam


# --------------------------------------------------------------------------------------------
# Nominal contraction and iteration counts
# --------------------------------------------------------------------------------------------


def contraction(lambda_, K_h) -> float:
    """rho(I - Lambda K_h): the asymptotic error contraction per ILC iteration.

    ``lambda_`` and ``K_h`` may each be a scalar, a vector (diagonal) or a square matrix."""
    K = _as_matrix(K_h, name="K_h")
    Lam = _as_matrix(lambda_, K.shape[0], name="lambda")
    if Lam.shape != K.shape:
        if Lam.shape == (1, 1):
            Lam = float(Lam[0, 0]) * np.eye(K.shape[0])
        elif K.shape == (1, 1):
            K = float(K[0, 0]) * np.eye(Lam.shape[0])
        else:
            raise ConfigError(_WHERE, "lambda", Lam.shape, f"shape {K.shape} to match K_h")
    return ilc_contraction(Lam, K)  # the learning core's rho(I - Lambda K_h), Eq. 15


def stable_gain_scale_range(lambda_, K_h) -> tuple[float, float]:
    """(0, c_max): the scale factors c for which c * Lambda still converges with this K_h.

    With mu_i = eig(Lambda K_h): |1 - c mu| < 1 iff 0 < c < 2 Re(mu)/|mu|^2, so
    c_max = min_i 2 Re(mu_i)/|mu_i|^2, and (0, 0) if some Re(mu_i) <= 0. Multiply by a scalar
    lambda to get the admissible lambda range: for scalar K_h, lambda * c_max = 2 / K_h; for a
    symmetric K_h and scalar lambda, 2 / mu_max(K_h).
    """
    K = _as_matrix(K_h, name="K_h")
    Lam = _as_matrix(lambda_, K.shape[0], name="lambda")
    if Lam.shape == (1, 1) and K.shape != (1, 1):
        Lam = float(Lam[0, 0]) * np.eye(K.shape[0])
    if K.shape == (1, 1) and Lam.shape != (1, 1):
        K = float(K[0, 0]) * np.eye(Lam.shape[0])
    mu = np.linalg.eigvals(Lam @ K)
    if np.any(mu.real <= 0.0):
        return (0.0, 0.0)
    return (0.0, float(np.min(2.0 * mu.real / np.abs(mu) ** 2)))


def iterations_to_ratio(rho: float, ratio: float) -> float:
    """ceil(log(ratio) / log(rho)): iterations until the error is ``ratio`` times its start.

    Returns ``math.inf`` when rho >= 1, 0 when ratio >= 1, 1 when rho == 0."""
    rho, ratio = float(rho), float(ratio)
    if not (ratio > 0.0):
        raise ConfigError(_WHERE, "error_ratio", ratio, "a ratio > 0 (e.g. 0.05 for 5 %)")
    if ratio >= 1.0:
        return 0
    if rho >= 1.0 or not math.isfinite(rho):
        return math.inf
    if rho <= 0.0:
        return 1
    return int(math.ceil(math.log(ratio) / math.log(rho) - 1e-12))


# --------------------------------------------------------------------------------------------
# Robust region, worst case, optimum
# --------------------------------------------------------------------------------------------


def _set_nlp(sset: StiffnessSet, name: str, objective):
    """An ipopt solve over (delta, v), |v| = 1, delta in the set, of ``objective(K(delta), v)``.

    Returns ``solve(delta0, v0) -> delta``, the optimum projected back into the set."""
    n, m = sset.n, sset.m
    d, v = ca.SX.sym("delta", m), ca.SX.sym("v", n)
    K: ca.DM | ca.SX = ca.DM(sset.K0_array())
    for i, S in enumerate(sset.direction_arrays()):
        K = K + d[i] * ca.DM(S)
    g, lbg, ubg = [ca.dot(v, v)], [1.0], [1.0]
    if sset.shape == "ball":
        g.append(ca.dot(d, d))
        lbg.append(-ca.inf)
        ubg.append(1.0)
    solver = ca.nlpsol(name, "ipopt", {"x": ca.vertcat(d, v), "f": objective(K, v), "g": ca.vertcat(*g)}, _IPOPT_OPTS)
    box = sset.shape == "box"
    bounds = {
        "lbx": [-1.0] * m + [-ca.inf] * n if box else [-ca.inf] * (m + n),
        "ubx": [1.0] * m + [ca.inf] * n if box else [ca.inf] * (m + n),
        "lbg": lbg,
        "ubg": ubg,
    }

    def solve(d0: np.ndarray, v0: np.ndarray) -> np.ndarray:
        x = np.array(solver(x0=np.concatenate([d0, v0]), **bounds)["x"]).reshape(-1)
        return np.clip(x[:m], -1, 1) if box else x[:m] / max(1.0, np.linalg.norm(x[:m]))

    return solve


def _nlp_extreme_eig(sset: StiffnessSet, sign: float, starts: Sequence[np.ndarray]) -> tuple[float, np.ndarray]:
    """min (sign=+1) or max (sign=-1) of v^T K(delta) v over the set and unit v, via ipopt."""
    solve = _set_nlp(sset, "eig_bound", lambda K, v: sign * ca.mtimes([v.T, K, v]))
    best, best_d = math.inf, np.zeros(sset.m)
    for d0 in starts:
        w, V = np.linalg.eigh(sset.matrix(d0))
        dd = solve(d0, V[:, 0] if sign > 0 else V[:, -1])
        # evaluate exactly at the (feasible) delta found
        val = sign * (
            np.min(np.linalg.eigvalsh(sset.matrix(dd))) if sign > 0 else np.max(np.linalg.eigvalsh(sset.matrix(dd)))
        )
        if val < best:
            best, best_d = val, dd
    return sign * best, best_d


def _starts(sset: StiffnessSet, n_random: int = 8, seed: int = 0) -> list[np.ndarray]:
    m = sset.m
    starts = [np.zeros(m)]
    if sset.shape == "box" and m <= 6:
        starts += [0.999 * v for v in sset.vertices()]
    else:
        eye = np.eye(m)
        starts += [0.999 * eye[i] for i in range(m)] + [-0.999 * eye[i] for i in range(m)]
        rng = np.random.default_rng(seed)
        for _ in range(n_random):
            z = rng.normal(size=m)
            z /= np.linalg.norm(z)
            starts.append(0.999 * z if sset.shape == "ball" else 0.999 * np.sign(z))
    return starts


def eigen_bounds(uncertainty: Uncertainty, method: str = "auto") -> tuple[float, float]:
    """(mu_lo, mu_hi): smallest / largest stiffness eigenvalue over the set (N/m).

    Interval: (k_lo, k_hi). Box set with ``method="auto"`` and m <= 12 directions: exact by vertex
    enumeration (mu_min is concave and mu_max convex in delta, so both extremes sit at corners).
    Otherwise (ball, or ``method="nlpsol"``): CasADi nlpsol multi-start. Raises ConfigError if the
    set contains a matrix that is not positive definite (mu_lo <= 0)."""
    u = _as_uncertainty(uncertainty)
    if isinstance(u, KhInterval):
        return (u.k_lo, u.k_hi)
    if u.m == 0:
        w = np.linalg.eigvalsh(u.K0_array())
        lo, hi = float(w[0]), float(w[-1])
    elif u.shape == "box" and method == "auto" and u.m <= 12:
        lo, hi = math.inf, -math.inf
        for v in u.vertices():
            w = np.linalg.eigvalsh(u.matrix(v))
            lo, hi = min(lo, float(w[0])), max(hi, float(w[-1]))
    else:
        st = _starts(u)
        lo, _ = _nlp_extreme_eig(u, +1.0, st)
        hi, _ = _nlp_extreme_eig(u, -1.0, st)
        # the grid can only tighten (extend) a local ipopt answer
        for d in u.grid(7, 4000):
            w = np.linalg.eigvalsh(u.matrix(d))
            lo, hi = min(lo, float(w[0])), max(hi, float(w[-1]))
    lo, hi = float(lo), float(hi)
    if lo <= 0.0:
        raise ConfigError(
            _WHERE,
            "K_h_set",
            f"min eigenvalue {lo:.6g} N/m",
            "a set of positive definite stiffness matrices (every member SPD)",
        )
    return (lo, hi)


def robust_lambda_range(uncertainty: Uncertainty) -> tuple[float, float]:
    """Open interval (0, 2 / mu_hi) of scalar lambda converging for every stiffness in the set."""
    lo, hi = eigen_bounds(uncertainty)
    return (0.0, 2.0 / hi)


def optimal_lambda(uncertainty: Uncertainty) -> tuple[float, float]:
    """(lambda*, rho*) minimising the worst-case contraction: 2/(mu_lo+mu_hi), (mu_hi-mu_lo)/(mu_hi+mu_lo)."""
    lo, hi = eigen_bounds(uncertainty)
    return (2.0 / (lo + hi), (hi - lo) / (hi + lo))


def worst_case_contraction_closed_form(lambda_, uncertainty: Uncertainty) -> float:
    """max(|1 - lambda mu_lo|, |1 - lambda mu_hi|)."""
    lam = _check_lambda(lambda_)
    lo, hi = eigen_bounds(uncertainty)
    return float(max(abs(1.0 - lam * lo), abs(1.0 - lam * hi)))


@dataclass(frozen=True)
class WorstCase:
    """Worst-case contraction max rho(I - lambda K) over an uncertainty set.

    ``rho`` is the reported value (the largest of the three estimates, all of which agree to
    solver tolerance for these convex-in-K problems); ``K_worst`` the maximising stiffness
    (scalar for an interval); ``converges_for_all`` iff rho < 1."""

    lambda_: float
    rho: float
    rho_nlpsol: float
    rho_grid: float
    rho_closed_form: float
    K_worst: object
    converges_for_all: bool


def worst_case_contraction(lambda_, uncertainty: Uncertainty, grid_points: int = 201) -> WorstCase:
    """Worst-case contraction over an interval or a :class:`StiffnessSet`: nlpsol + grid + closed form.

    NLP (ipopt): maximise (v^T (I - lambda K(delta)) v)^2 s.t. v^T v = 1, delta in the set (for
    symmetric M, max over unit v of |v^T M v| is rho(M)); for an interval, maximise
    (1 - lambda k)^2 over k in [k_lo, k_hi]. Non-convex in general, so multi-start from the box
    corners / interval ends / sphere points, keeping the best.
    """
    lam = _check_lambda(lambda_)
    u = _as_uncertainty(uncertainty)
    cf = worst_case_contraction_closed_form(lam, u)
    if isinstance(u, KhInterval):
        k = ca.SX.sym("k")
        solver = ca.nlpsol("wc_interval", "ipopt", {"x": k, "f": -((1 - lam * k) ** 2)}, _IPOPT_OPTS)
        best, k_best = -math.inf, u.k_lo
        for k0 in (u.k_lo, u.k_hi, 0.5 * (u.k_lo + u.k_hi)):
            sol = solver(x0=k0, lbx=u.k_lo, ubx=u.k_hi)
            kk = float(np.clip(float(sol["x"]), u.k_lo, u.k_hi))
            val = abs(1.0 - lam * kk)
            if val > best:
                best, k_best = val, kk
        ks = np.linspace(u.k_lo, u.k_hi, grid_points)
        rho_grid = float(np.max(np.abs(1.0 - lam * ks)))
        rho_nlp = best
        K_worst: object = k_best
    else:
        n, m = u.n, u.m
        eye = ca.DM.eye(n)
        solve = _set_nlp(u, "wc_set", lambda K, v: -((ca.mtimes([v.T, eye - lam * K, v])) ** 2))
        best, d_best = -math.inf, np.zeros(m)
        for d0 in _starts(u):
            w, V = np.linalg.eigh(np.eye(n) - lam * u.matrix(d0))
            dd = solve(d0, V[:, int(np.argmax(np.abs(w)))])
            val = spectral_radius(np.eye(n) - lam * u.matrix(dd))
            if val > best:
                best, d_best = val, dd
        rho_nlp = best
        pts = u.grid(11 if m <= 3 else 5, 20000)
        rho_grid = max(spectral_radius(np.eye(n) - lam * u.matrix(p)) for p in pts)
        K_worst = u.matrix(d_best)
    rho = max(rho_nlp, rho_grid, cf)
    return WorstCase(
        lambda_=lam,
        rho=rho,
        rho_nlpsol=rho_nlp,
        rho_grid=rho_grid,
        rho_closed_form=cf,
        K_worst=K_worst,
        converges_for_all=rho < 1.0,
    )


# --------------------------------------------------------------------------------------------
# (a) dead zone, (b) sensor noise
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DeadZoneResult:
    """Residual waypoint error left by a force threshold f_tau.

    ``residual_band_m``: per-axis bound max |E_j| over the dead zone (scalar K_h: f_tau / K_h).
    ``residual_norm_m``: bound on ||E|| (norm threshold: f_tau / sigma_min(K_h)).
    ``residual_without_dead_zone_m`` = 0: the paper's ILC (Eq. 12) uses all forces and, in the
    noise-free model, converges to E = 0; the threshold gates the Adam step."""

    f_tau_N: float
    threshold: str
    residual_band_m: np.ndarray
    residual_norm_m: float
    residual_without_dead_zone_m: float = 0.0


def dead_zone_residual(f_tau, K_h, threshold: str = "norm") -> DeadZoneResult:
    """Residual error band when the update only acts while the force exceeds ``f_tau``.

    ``threshold="norm"`` (the paper's ||F|| > f_tau): the update stops once ||K_h E|| <= f_tau, so
    ||E|| <= f_tau / sigma_min(K_h) and |E_j| <= f_tau ||row_j(K_h^-1)||_2.
    ``threshold="per_axis"`` (|F_i| > f_tau per axis): |E_j| <= f_tau ||row_j(K_h^-1)||_1 and
    ||E|| <= f_tau ||K_h^-1||_(inf->2). For scalar K_h both give f_tau / K_h."""
    f_tau = float(f_tau)
    if not math.isfinite(f_tau) or f_tau < 0.0:
        raise ConfigError(_WHERE, "f_tau", f_tau, "a force threshold >= 0 N")
    if threshold not in ("norm", "per_axis"):
        raise ConfigError(_WHERE, "threshold", threshold, '"norm" or "per_axis"')
    K = _as_matrix(K_h, name="K_h")
    Kinv = np.linalg.inv(K)
    if threshold == "norm":
        band = f_tau * np.linalg.norm(Kinv, axis=1)
        norm = f_tau / float(np.min(np.linalg.svd(K, compute_uv=False)))
    else:
        band = f_tau * np.sum(np.abs(Kinv), axis=1)
        # max ||K^-1 F||_2 over the box |F_i| <= f_tau: attained at a corner
        n = K.shape[0]
        norm = max(float(np.linalg.norm(Kinv @ (f_tau * np.array(s)))) for s in itertools.product((-1, 1), repeat=n))
    return DeadZoneResult(f_tau_N=f_tau, threshold=threshold, residual_band_m=band, residual_norm_m=norm)


@dataclass(frozen=True)
class NoiseFloor:
    """Stationary waypoint-error statistics under white force-sensor noise.

    ``covariance_m2`` (n x n; 1 x 1 for scalars), ``std_m`` per axis, ``rms_norm_m`` =
    sqrt(trace), ``force_std_N`` = per-axis std of the true interaction force K_h E.
    ``closed_form_variance_m2`` is the scalar formula lambda sigma^2/(M K (2 - lambda K)) (None in
    the matrix case). Infinite when the ILC does not converge."""

    sigma_N: float
    samples_per_waypoint: int
    covariance_m2: np.ndarray
    std_m: np.ndarray
    rms_norm_m: float
    force_std_N: np.ndarray
    closed_form_variance_m2: float | None


def noise_floor(lambda_, K_h, sigma, samples_per_waypoint: int = 1, noise_cov=None) -> NoiseFloor:
    """Stationary error covariance of E_{t+1} = (I - Lambda K_h) E_t + Lambda n_t.

    n_t: white, zero mean, covariance Sigma / M with Sigma = sigma^2 I (or ``noise_cov``) and
    M = ``samples_per_waypoint`` (averaging M independent samples per waypoint divides the
    variance by M). Scalar: lambda sigma^2 / (M K (2 - lambda K)); matrix: X solving
    X = A X A^T + Lambda Sigma Lambda^T / M (``scipy.linalg.solve_discrete_lyapunov``)."""
    sigma = float(sigma)
    if not math.isfinite(sigma) or sigma < 0.0:
        raise ConfigError(_WHERE, "sensor_sigma_N", sigma, "a noise standard deviation >= 0 N")
    M = int(samples_per_waypoint)
    if M < 1:
        raise ConfigError(_WHERE, "samples_per_waypoint", samples_per_waypoint, "an integer >= 1")
    K = _as_matrix(K_h, name="K_h")
    n = K.shape[0]
    Lam = _as_matrix(lambda_, n, name="lambda")
    if Lam.shape == (1, 1) and n > 1:
        Lam = float(Lam[0, 0]) * np.eye(n)
    if Lam.shape != K.shape:
        raise ConfigError(_WHERE, "lambda", Lam.shape, f"shape {K.shape} to match K_h")
    Sigma = sigma**2 * np.eye(n) if noise_cov is None else np.atleast_2d(np.asarray(noise_cov, dtype=float))
    A = np.eye(n) - Lam @ K
    closed = None
    if n == 1:
        lam, k = float(Lam[0, 0]), float(K[0, 0])
        s2 = float(Sigma[0, 0])
        lk = lam * k
        closed = lam * s2 / (M * k * (2.0 - lk)) if 0.0 < lk < 2.0 else math.inf
    if spectral_radius(A) >= 1.0:
        X = np.full((n, n), math.inf)
        return NoiseFloor(sigma, M, X, np.full(n, math.inf), math.inf, np.full(n, math.inf), closed)
    X = scipy.linalg.solve_discrete_lyapunov(A, Lam @ Sigma @ Lam.T / M)
    X = 0.5 * (X + X.T)
    std = np.sqrt(np.clip(np.diag(X), 0.0, None))
    fstd = np.sqrt(np.clip(np.diag(K @ X @ K.T), 0.0, None))
    return NoiseFloor(sigma, M, X, std, float(math.sqrt(max(np.trace(X), 0.0))), fstd, closed)


# --------------------------------------------------------------------------------------------
# Simulation of the linear ILC (for figures)
# --------------------------------------------------------------------------------------------


def simulate_ilc(
    lambda_,
    K_h,
    E0,
    n_iter: int,
    *,
    f_tau: float = 0.0,
    sigma: float = 0.0,
    samples_per_waypoint: int = 1,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """Iterate the linear ILC on one waypoint: returns E_0..E_n_iter, shape (n_iter+1, n).

    Measured force F = K_h (W_tar - W) + n (n ~ N(0, sigma^2/M I)); the waypoint moves by
    Lambda F only if ||F|| > f_tau (f_tau = 0: the paper's ILC, no dead zone)."""
    K = _as_matrix(K_h, name="K_h")
    n = K.shape[0]
    Lam = _as_matrix(lambda_, n, name="lambda")
    if Lam.shape == (1, 1) and n > 1:
        Lam = float(Lam[0, 0]) * np.eye(n)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    E = np.zeros((int(n_iter) + 1, n))
    E[0] = np.broadcast_to(np.asarray(E0, dtype=float), (n,))
    s = float(sigma) / math.sqrt(int(samples_per_waypoint))
    for t in range(int(n_iter)):
        F = -K @ E[t] + (s * gen.standard_normal(n) if s > 0 else 0.0)
        E[t + 1] = E[t] + (Lam @ F if np.linalg.norm(F) > f_tau else 0.0)
    return E
