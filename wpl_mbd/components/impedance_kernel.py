"""The DART Sawyer's impedance law (Eq. 1-3, ``dart_sawyer``'s module docstring) as one compiled call,
and its outputs from its state as another (:func:`hand_outputs`).

:func:`impedance_torque` does in one numba-compiled call what ``DartSawyer._law`` does in
about twenty numpy calls, plus the effort-limit clip and the running maximum of |tau|. Its
DART inputs are the state (q, dq, J, T) and three queries: ``M(q)`` (``getMassMatrix``),
``dJ`` (``getJacobianClassicDeriv``) and ``c + g`` (``getCoriolisAndGravityForces``). With
``M`` at hand, ``M^-1 J^T`` is a Cholesky solve here and ``tau_0 = M x`` a product, so the law
needs neither ``getInvMassMatrix`` nor DART's inverse-dynamics pass. Same math as ``_law``;
the sums run in another order, so the torques agree with it to rounding, not to the bit:
~1e-13 relative where the arm works, up to ~1e-8 near a singular J, where both are rounding
amplified by the conditioning (tests/test_impedance_kernel.py).

Layout (DART's row order for 6-D task quantities: angular rows 0:3, linear rows 3:6):
``held`` = [c (6); a_r (3); f (6)] from ``DartSawyer._law_inputs``; ``pose_gain`` the 6x16
map of the hand transform flattened column-major to [ko_p e_R; -K_p p]; ``gains`` =
[rate gain (6); kn_p q_0 (7); kn_p; kn_d].
"""

from __future__ import annotations

import numpy as np
from numba import njit


def _compiled(**options):
    """``numba.njit`` with its on-disk cache (``NUMBA_CACHE_DIR``, else beside this file, else
    ``~/.cache/numba``); without the cache where none of them is writable (compiled per process)."""

    def decorate(function):
        try:
            return njit(cache=True, **options)(function)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return njit(**options)(function)

    return decorate


#: status codes of :func:`impedance_torque`
OK, SATURATED, NOT_FINITE, NOT_POSITIVE_DEFINITE = 0, 1, 2, 3


@_compiled(inline="always")
def _cholesky(a, n):
    """Lower Cholesky factor of the leading n x n block of ``a``; ok = False if not positive definite."""
    lower = np.zeros((n, n))
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= lower[j, k] * lower[j, k]
        if not s > 0.0:  # also catches NaN
            return lower, False
        d = np.sqrt(s)
        lower[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= lower[i, k] * lower[j, k]
            lower[i, j] = s / d
    return lower, True


@_compiled(inline="always")
def _solve_into(lower, n, b, col):
    """Solve (L L^T) y = b[:, col] in place."""
    for i in range(n):
        s = b[i, col]
        for k in range(i):
            s -= lower[i, k] * b[k, col]
        b[i, col] = s / lower[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i, col]
        for k in range(i + 1, n):
            s -= lower[k, i] * b[k, col]
        b[i, col] = s / lower[i, i]


@_compiled()
def impedance_torque(q, dq, jac, pose, mass, djac, cg, held, pose_gain, gains, limits, max_abs):
    """(tau, status): the law's clipped torque (``max_abs`` updated in place) and a status code.

    ``status``: OK; SATURATED (tau clipped to ``limits``); NOT_FINITE (tau not finite, not
    clipped, ``max_abs`` untouched); NOT_POSITIVE_DEFINITE (M or J M^-1 J^T not numerically
    positive definite: tau is not computed, the caller falls back to the LU law)."""
    tau = np.empty(7)
    lower_m, ok = _cholesky(mass, 7)
    if not ok:
        return tau, NOT_POSITIVE_DEFINITE
    # Y = M^-1 J^T (7x6); A = J Y (6x6, = Lambda6^-1)
    y = np.empty((7, 6))
    for i in range(7):
        for r in range(6):
            y[i, r] = jac[r, i]
    for r in range(6):
        _solve_into(lower_m, 7, y, r)
    a = np.empty((6, 6))
    for r in range(6):
        for s in range(6):
            acc = 0.0
            for i in range(7):
                acc += jac[r, i] * y[i, s]
            a[r, s] = acc
    # posture: x = kn_p (q_0 - q) - kn_d dq
    kn_p, kn_d = gains[13], gains[14]
    x = np.empty(7)
    for i in range(7):
        x[i] = gains[6 + i] - kn_p * q[i] - kn_d * dq[i]
    # r = pose terms - rate gain * (J dq) + c; then r_lin <- A_lin r_lin + a_r; rhs = r - dJ dq - J x
    rvec = np.empty(6)
    for r in range(6):
        s = held[r]
        for b in range(4):
            for k in range(4):
                s += pose_gain[r, k + 4 * b] * pose[k, b]
        jdq = 0.0
        for i in range(7):
            jdq += jac[r, i] * dq[i]
        rvec[r] = s - gains[r] * jdq
    rhs = np.empty((6, 1))
    for r in range(6):
        v = rvec[r]
        if r >= 3:
            v = held[3 + r]  # a_r (held[6:9])
            for s in range(3):
                v += a[r, 3 + s] * rvec[3 + s]
        for i in range(7):
            v -= djac[r, i] * dq[i] + jac[r, i] * x[i]
        rhs[r, 0] = v
    lower_a, ok = _cholesky(a, 6)
    if not ok:
        return tau, NOT_POSITIVE_DEFINITE
    _solve_into(lower_a, 6, rhs, 0)
    # tau = J^T (y - f) + M x + (c + g)
    inside = 0
    for i in range(7):
        t = cg[i]
        for k in range(7):
            t += mass[i, k] * x[k]
        for r in range(6):
            t += jac[r, i] * (rhs[r, 0] - held[9 + r])
        tau[i] = t
        if abs(t) <= limits[i]:
            inside += 1
    status = OK
    if inside != 7:
        for i in range(7):
            if not np.isfinite(tau[i]):
                return tau, NOT_FINITE
        for i in range(7):
            tau[i] = min(max(tau[i], -limits[i]), limits[i])
        status = SATURATED
    for i in range(7):
        m = abs(tau[i])
        if m > max_abs[i]:
            max_abs[i] = m
    return tau, status


@_compiled()
def hand_outputs(q, dq, jac, pose, origin):
    """The DART Sawyer's 13 outputs from its state: [p - origin (3); J_v dq (3); q (7)]."""
    out = np.empty(13)
    for i in range(3):
        out[i] = pose[i, 3] - origin[i]
        v = 0.0
        for k in range(7):
            v += jac[3 + i, k] * dq[k]
        out[3 + i] = v
    for k in range(7):
        out[6 + k] = q[k]
    return out
