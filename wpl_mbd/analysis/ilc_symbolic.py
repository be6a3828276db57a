"""Symbolic (CasADi SX) derivation of the ILC error map and a check of the paper's proof.

The paper's ILC update (Eq. 12) and human model (Eq. 4/13) are

    W_{t+1} = W_t + Lambda F_t,        F_t = K_h (W_tar - W_t),

so with E_t = W_t - W_tar the waypoint error obeys the linear map

    E_{t+1} = (I - Lambda K_h) E_t = A E_t.                              (Eq. 15)

Scalar case (the paper's): ``Lambda = lambda``, ``K_h = k`` scalar, ``K^ = lambda k``. With the
Lyapunov candidate V = E^T P E (Eq. 16), Delta V = E^T (A^T P A - P) E = ((1 - K^)^2 - 1) E^T P E
= K^ (K^ - 2) E^T P E, which is the paper's Eq. 17; it is negative for every SPD P iff
0 < K^ < 2. :func:`verify_eq17` derives both sides in CasADi and proves their difference is the
zero polynomial. (The paper's *printed* middle line has a sign typo: it writes
``- K^ E^T P K^ E`` where the expansion gives ``+ K^2 E^T P E``; with that sign the line would
sum to ``-K^(K^ + 2) E^T P E``. :func:`paper_eq17_printed_expansion_residual` shows it.)

Matrix case: ``K_h`` an SPD (possibly coupled) stiffness matrix, ``Lambda`` scalar, diagonal or
full. Convergence holds iff the spectral radius rho(I - Lambda K_h) < 1; a valid Lyapunov matrix
is P solving the discrete Lyapunov equation A^T P A - P = -Q (Q SPD), for which
Delta V = -E^T Q E < 0. The paper's step

    (E - K^E)^T P (E - K^E) - E^T P E  =  K^(K^ - 2) E^T P E

moves K^ across P and out of the transpose, i.e. it needs K^ = K^^T and K^ P = P K^ (true when
K^ is a scalar). For symmetric K^ the defect is exactly

    Delta V_true - Delta V_paper = E^T [K^, P] (K^ - I) E,   [K^, P] = K^ P - P K^,

(:func:`commutator_identity_check` proves it symbolically), and for a non-symmetric K^ = Lambda K_h
(per-axis learning rates with a coupled stiffness) the paper's formula can be wrong even with
P = I: :func:`non_commuting_counterexample` gives a convergent case (rho < 1) where the paper's
formula says V = E^T E decreases for all E while it actually increases for E = e_2; the
Lyapunov-equation P is right. (For diagonal positive Lambda, P = Lambda^-1 repairs the paper's
argument: Lambda K_h is self-adjoint in that inner product.)

"Simplifies to zero" is decided by an exact polynomial expansion in CasADi: the difference is
expanded coefficient by coefficient with ``casadi.poly_coeff`` over every symbol, the leaves are
constant-folded numbers, and the identity holds iff every coefficient is structurally zero.
``casadi.simplify`` alone (constant folding and trivial-operation removal) is also applied and
reported, but it does not cancel like terms, so it is not relied on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg

from ..errors import ConfigError

_WHERE = "<analysis>"

__all__ = [
    "ErrorMap",
    "IdentityCheck",
    "MatrixILCResult",
    "NonCommutingCounterexample",
    "commutator_identity_check",
    "derive_error_map",
    "expand_polynomial",
    "is_polynomial",
    "lyapunov_P",
    "lyapunov_delta_V",
    "matrix_ilc_analysis",
    "non_commuting_counterexample",
    "paper_delta_V",
    "paper_eq17_printed_expansion_residual",
    "paper_formula_residual",
    "paper_formula_residual_matrix",
    "spectral_radius",
    "true_delta_V",
    "verify_eq17",
]


# --------------------------------------------------------------------------------------------
# Exact polynomial expansion in CasADi
# --------------------------------------------------------------------------------------------

_POLY_OPS = {
    ca.OP_ASSIGN,
    ca.OP_ADD,
    ca.OP_SUB,
    ca.OP_MUL,
    ca.OP_NEG,
    ca.OP_SQ,
    ca.OP_TWICE,
    ca.OP_CONST,
    ca.OP_INPUT,
    ca.OP_OUTPUT,
}


def is_polynomial(expr: ca.SX) -> bool:
    """True if the SX expression uses only +, -, *, squares, non-negative integer constant powers
    and division by constants (so that ``casadi.poly_coeff`` is safe on it)."""
    expr = ca.SX(expr)
    syms = ca.symvar(expr)
    x = ca.vertcat(*syms) if syms else ca.SX.sym("_dummy")
    f = ca.Function("poly_check", [x], [ca.vec(expr)], {"live_variables": False})
    const_val: dict[int, float] = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        out = f.instruction_output(k)
        if op == ca.OP_CONST:
            const_val[out[0]] = float(f.instruction_constant(k))
            continue
        if op in _POLY_OPS:
            continue
        ins = f.instruction_input(k)
        if op == ca.OP_DIV and ins[1] in const_val and const_val[ins[1]] != 0.0:
            continue
        if op == ca.OP_CONSTPOW and ins[1] in const_val:
            p = const_val[ins[1]]
            if p >= 0 and float(p).is_integer():
                continue
        return False
    return True


def expand_polynomial(expr: ca.SX, variables: Sequence[ca.SX] | ca.SX | None = None) -> dict[tuple[int, ...], float]:
    """Expand a scalar polynomial SX expression into ``{exponents: coefficient}``.

    ``variables`` defaults to every symbol in ``expr`` (in ``casadi.symvar`` order). The expansion
    is exact: ``casadi.poly_coeff`` is applied variable by variable, and the leaves are
    constant-folded numbers. Zero coefficients are dropped, so the expression is identically zero
    iff the returned dict is empty.
    """
    expr = ca.SX(expr)
    if expr.numel() != 1:
        raise ConfigError(_WHERE, "expr", expr.shape, "a scalar SX expression")
    if variables is None:
        vars_ = list(ca.symvar(expr))
    elif isinstance(variables, ca.SX):
        vars_ = [variables[i] for i in range(variables.numel())]
    else:
        vars_ = [ca.SX(v) for v in variables]
    if not is_polynomial(expr):
        raise ConfigError(_WHERE, "expr", str(expr)[:80], "a polynomial expression (+, -, *, integer powers)")
    out: dict[tuple[int, ...], float] = {}

    def rec(e: ca.SX, idx: int, exps: tuple[int, ...]) -> None:
        e = ca.simplify(e)
        if e.is_zero():
            return
        if idx == len(vars_):
            if not e.is_constant():
                raise ConfigError(
                    _WHERE,
                    "variables",
                    [str(v) for v in vars_],
                    f"all symbols of the expression (left over: {ca.symvar(e)})",
                )
            val = float(ca.evalf(e))
            if val != 0.0:
                out[exps] = out.get(exps, 0.0) + val
            return
        v = vars_[idx]
        if not ca.depends_on(e, v):
            rec(e, idx + 1, exps + (0,))
            return
        coeffs = ca.vertsplit(ca.poly_coeff(e, v))  # highest degree first
        deg = len(coeffs) - 1
        for j, c in enumerate(coeffs):
            rec(c, idx + 1, exps + (deg - j,))

    rec(expr, 0, ())
    return out


def _sym_matrix(name: str, n: int, symmetric: bool) -> tuple[ca.SX, list[ca.SX]]:
    """An n x n SX matrix of fresh symbols (symmetric: n(n+1)/2 of them) and the symbol list."""
    m = ca.SX.zeros(n, n)
    syms: list[ca.SX] = []
    for i in range(n):
        for j in range(n):
            if symmetric and j < i:
                m[i, j] = m[j, i]
                continue
            s = ca.SX.sym(f"{name}_{i}{j}")
            m[i, j] = s
            syms.append(s)
    return m, syms


@dataclass(frozen=True)
class IdentityCheck:
    """Result of proving ``lhs - rhs == 0`` as a polynomial identity in CasADi.

    ``identically_zero`` is the verdict of the exact expansion (``nonzero_terms`` lists the
    surviving monomials as ``{exponents: coefficient}`` over ``variables``).
    ``simplify_structural_zero`` says whether ``casadi.simplify`` alone already returned a
    structural zero (it usually does not: it folds constants but does not cancel like terms).
    ``hessian_zero`` is the same exact test applied to every entry of the difference's Hessian in
    the error ``E`` (the difference is a quadratic form in E, so it vanishes iff its Hessian and
    its value/gradient at E = 0 do); ``numeric_max_abs`` is the largest |difference| over seeded
    random numeric samples.
    """

    identically_zero: bool
    simplify_structural_zero: bool
    hessian_zero: bool
    numeric_max_abs: float
    nonzero_terms: dict = field(default_factory=dict)
    variables: tuple[str, ...] = ()
    difference: str = ""


def _check_identity(diff: ca.SX, E: ca.SX, variables: list[ca.SX], n_samples: int = 20, seed: int = 0) -> IdentityCheck:
    diff = ca.SX(diff)
    terms = expand_polynomial(diff, variables)
    simp = bool(ca.simplify(diff).is_zero())
    # Hessian-in-E test: diff is a quadratic form in E, so diff == 0 iff value and gradient at
    # E = 0 vanish and every Hessian entry is the zero polynomial.
    H, g = ca.hessian(diff, E)
    at0 = [ca.substitute(diff, E, ca.DM.zeros(E.numel()))]
    at0 += ca.vertsplit(ca.substitute(g, E, ca.DM.zeros(E.numel())))
    hess_zero = all(not expand_polynomial(h, variables) for h in ca.vertsplit(ca.vec(H)))
    hess_zero = hess_zero and all(not expand_polynomial(a, variables) for a in at0)
    xs = ca.vertcat(*variables)
    f = ca.Function("diff", [xs], [diff])
    rng = np.random.default_rng(seed)
    num = max(abs(float(f(rng.uniform(-2.0, 2.0, xs.numel())))) for _ in range(n_samples))
    return IdentityCheck(
        identically_zero=not terms,
        simplify_structural_zero=simp,
        hessian_zero=hess_zero,
        numeric_max_abs=num,
        nonzero_terms={k: v for k, v in terms.items()},
        variables=tuple(str(v) for v in variables),
        difference=str(ca.simplify(diff)) if len(str(diff)) < 400 else str(diff)[:400] + "...",
    )


# --------------------------------------------------------------------------------------------
# Error map E_{t+1} = (I - Lambda K_h) E_t
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ErrorMap:
    """The ILC error map derived symbolically from Eq. 12-13.

    ``A`` is the SX matrix with E_{t+1} = A E_t, obtained as the Jacobian of E_{t+1} w.r.t. E_t
    after substituting W_t = E_t + W_tar into W_{t+1} - W_tar. ``affine_residual_zero`` proves
    E_{t+1} - A E_t is identically zero (the map is linear and does not depend on W_tar);
    ``matches_closed_form`` proves A == I - Lambda K_h entry by entry.
    ``lam_symbols`` / ``K_symbols`` are the free parameters (scalar, diagonal or full Lambda;
    scalar or symmetric K_h) in the order :meth:`evaluate` expects them.
    """

    n: int
    stiffness: str
    gain: str
    A: ca.SX
    E: ca.SX
    W_tar: ca.SX
    Lambda: ca.SX
    K_h: ca.SX
    lam_symbols: tuple
    K_symbols: tuple
    affine_residual_zero: bool
    matches_closed_form: bool

    def function(self) -> ca.Function:
        """CasADi Function ``(lam_params, K_params) -> A``."""
        return ca.Function(
            "ilc_error_map",
            [ca.vertcat(*self.lam_symbols), ca.vertcat(*self.K_symbols)],
            [self.A],
            ["lam", "K_h"],
            ["A"],
        )

    def evaluate(self, lambda_, K_h) -> np.ndarray:
        """Numeric A for concrete Lambda (scalar / diagonal vector / matrix) and K_h."""
        lam = np.asarray(lambda_, dtype=float)
        K = np.asarray(K_h, dtype=float)
        if self.gain == "scalar":
            lam_p = lam.reshape(-1)[:1]
        elif self.gain == "diagonal":
            lam_p = np.diag(lam) if lam.ndim == 2 else lam.reshape(-1)
        else:
            lam_p = lam.reshape(self.n, self.n).reshape(-1)
        if self.stiffness == "scalar":
            K_p = K.reshape(-1)[:1]
        else:
            K = K.reshape(self.n, self.n)
            K_p = np.array([K[i, j] for i in range(self.n) for j in range(i, self.n)])
        return np.array(self.function()(lam_p, K_p), dtype=float)


def derive_error_map(n: int = 1, stiffness: str = "scalar", gain: str = "scalar") -> ErrorMap:
    """Derive E_{t+1} = A E_t from W_{t+1} = W_t + Lambda K_h (W_tar - W_t) in CasADi SX.

    ``n`` is the error dimension (1, 2 or 3), ``stiffness`` is "scalar" (the paper's K_h) or
    "matrix" (symmetric n x n), ``gain`` is "scalar" (the paper's lambda), "diagonal" (per-axis
    rates) or "full".
    """
    if n not in (1, 2, 3):
        raise ConfigError(_WHERE, "n", n, "1, 2 or 3")
    if stiffness not in ("scalar", "matrix"):
        raise ConfigError(_WHERE, "stiffness", stiffness, '"scalar" or "matrix"')
    if gain not in ("scalar", "diagonal", "full"):
        raise ConfigError(_WHERE, "gain", gain, '"scalar", "diagonal" or "full"')
    W_t = ca.SX.sym("W_t", n)
    W_tar = ca.SX.sym("W_tar", n)
    E = ca.SX.sym("E", n)
    if gain == "scalar":
        lam = ca.SX.sym("lambda")
        Lam = lam * ca.SX.eye(n)
        lam_syms: tuple[ca.SX, ...] = (lam,)
    elif gain == "diagonal":
        lv = ca.SX.sym("lambda", n)
        Lam = ca.diag(lv)
        lam_syms = tuple(lv[i] for i in range(n))
    else:
        Lam, ls = _sym_matrix("lambda", n, symmetric=False)
        lam_syms = tuple(ls)
    if stiffness == "scalar":
        k = ca.SX.sym("K_h")
        K = k * ca.SX.eye(n)
        K_syms: tuple[ca.SX, ...] = (k,)
    else:
        K, ks = _sym_matrix("K_h", n, symmetric=True)
        K_syms = tuple(ks)
    F_t = ca.mtimes(K, W_tar - W_t)  # Eq. 13
    W_next = W_t + ca.mtimes(Lam, F_t)  # Eq. 12
    E_next = ca.substitute(W_next - W_tar, W_t, E + W_tar)  # Eq. 14-15 with E = W - W_tar
    A = ca.jacobian(E_next, E)
    all_vars = list(lam_syms) + list(K_syms) + [E[i] for i in range(n)] + [W_tar[i] for i in range(n)]
    resid = E_next - ca.mtimes(A, E)
    affine_zero = all(not expand_polynomial(r, all_vars) for r in ca.vertsplit(resid))
    closed = ca.SX.eye(n) - ca.mtimes(Lam, K)
    cf_zero = all(not expand_polynomial(d, all_vars) for d in ca.vertsplit(ca.vec(A - closed)))
    return ErrorMap(
        n=n,
        stiffness=stiffness,
        gain=gain,
        A=A,
        E=E,
        W_tar=W_tar,
        Lambda=Lam,
        K_h=K,
        lam_symbols=lam_syms,
        K_symbols=K_syms,
        affine_residual_zero=affine_zero,
        matches_closed_form=cf_zero,
    )


# --------------------------------------------------------------------------------------------
# Eq. 17 for scalar K_h
# --------------------------------------------------------------------------------------------


def _eq17_parts(n: int):
    emap = derive_error_map(n, "scalar", "scalar")
    (lam,), (k,) = emap.lam_symbols, emap.K_symbols
    P, p_syms = _sym_matrix("P", n, symmetric=True)
    E = emap.E
    E_next = ca.mtimes(emap.A, E)
    dV = ca.mtimes([E_next.T, P, E_next]) - ca.mtimes([E.T, P, E])  # V(E_{t+1}) - V(E_t)
    Khat = lam * k
    EPE = ca.mtimes([E.T, P, E])
    variables = [lam, k] + [E[i] for i in range(n)] + p_syms
    return emap, dV, Khat, EPE, P, E, variables


def verify_eq17(n: int = 1) -> IdentityCheck:
    """Prove the paper's Eq. 17 for scalar K_h and an n-dimensional error.

    Builds Delta V = V(E_{t+1}) - V(E_t) with V = E^T P E (symmetric symbolic P) and E_{t+1} from
    :func:`derive_error_map`, and the paper's K^ (K^ - 2) E^T P E with K^ = lambda K_h, then
    shows the difference is the zero polynomial in (lambda, K_h, E, P).
    """
    _, dV, Khat, EPE, _, E, variables = _eq17_parts(n)
    paper = Khat * (Khat - 2) * EPE
    return _check_identity(dV - paper, E, variables)


def paper_eq17_printed_expansion_residual(n: int = 1) -> IdentityCheck:
    """The paper's printed third line of Eq. 17 minus the true Delta V (scalar K_h).

    Printed: E^TPE - K^E^TPE - E^TPK^E - K^E^TPK^E - E^TPE. The correct last term is
    ``+ K^^2 E^T P E``; the check returns the nonzero residual ``-2 K^^2 E^T P E`` (the final line
    of Eq. 17 is nevertheless right).
    """
    _, dV, Khat, EPE, _, E, variables = _eq17_parts(n)
    printed = EPE - Khat * EPE - Khat * EPE - Khat * Khat * EPE - EPE
    return _check_identity(printed - dV, E, variables)


def commutator_identity_check(n: int = 2) -> IdentityCheck:
    """Prove Delta V_true - Delta V_paper == E^T [K^, P](K^ - I) E for symmetric K^ (n x n).

    Delta V_true = E^T((I-K^)^T P (I-K^) - P)E; Delta V_paper = E^T P K^(K^ - 2I) E (the paper's
    Eq. 17 read as a matrix expression). The defect vanishes when K^ and P commute.
    """
    K, k_syms = _sym_matrix("Khat", n, symmetric=True)
    P, p_syms = _sym_matrix("P", n, symmetric=True)
    E = ca.SX.sym("E", n)
    I = ca.SX.eye(n)  # noqa: E741 - the identity, as in the equations
    A = I - K
    dV = ca.mtimes([E.T, A.T, P, A, E]) - ca.mtimes([E.T, P, E])
    paper = ca.mtimes([E.T, P, K, K - 2 * I, E])
    comm = ca.mtimes(K, P) - ca.mtimes(P, K)
    predicted = ca.mtimes([E.T, comm, K - I, E])
    variables = k_syms + p_syms + [E[i] for i in range(n)]
    return _check_identity(dV - paper - predicted, E, variables)


# --------------------------------------------------------------------------------------------
# Numeric matrix case
# --------------------------------------------------------------------------------------------


def _as_matrix(x, n: int | None = None, name: str = "matrix") -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return a.reshape(1, 1) if n is None else a * np.eye(n)
    if a.ndim == 1:
        return np.diag(a)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ConfigError(_WHERE, name, a.shape, "a scalar, a vector (diagonal) or a square matrix")
    return a


def spectral_radius(M) -> float:
    """max |eig(M)|."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def lyapunov_P(A, Q=None) -> np.ndarray:
    """P solving A^T P A - P = -Q (default Q = I) via ``scipy.linalg.solve_discrete_lyapunov``.

    P is SPD iff rho(A) < 1 (for SPD Q)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    Q = np.eye(A.shape[0]) if Q is None else np.atleast_2d(np.asarray(Q, dtype=float))
    P = scipy.linalg.solve_discrete_lyapunov(A.T, Q)
    return 0.5 * (P + P.T)


def true_delta_V(K_hat, P, E) -> float:
    """Delta V = V(E_{t+1}) - V(E_t) with E_{t+1} = (I - K^)E, V = E^T P E."""
    K_hat = np.atleast_2d(np.asarray(K_hat, dtype=float))
    E = np.asarray(E, dtype=float).reshape(-1)
    P = np.atleast_2d(np.asarray(P, dtype=float))
    A = np.eye(K_hat.shape[0]) - K_hat
    En = A @ E
    return float(En @ P @ En - E @ P @ E)


def paper_delta_V(K_hat, P, E) -> float:
    """The paper's Eq. 17 read as a matrix formula: E^T P K^ (K^ - 2I) E."""
    K_hat = np.atleast_2d(np.asarray(K_hat, dtype=float))
    E = np.asarray(E, dtype=float).reshape(-1)
    P = np.atleast_2d(np.asarray(P, dtype=float))
    n = K_hat.shape[0]
    return float(E @ P @ K_hat @ (K_hat - 2 * np.eye(n)) @ E)


def paper_formula_residual_matrix(K_hat, P) -> np.ndarray:
    """Symmetric R with Delta V_true - Delta V_paper = E^T R E for every E.

    R = sym(A^T P A - P - P K^(K^ - 2I)), A = I - K^; R = 0 when K^ is a scalar multiple of I, or
    symmetric and commuting with P."""
    K_hat = np.atleast_2d(np.asarray(K_hat, dtype=float))
    P = np.atleast_2d(np.asarray(P, dtype=float))
    n = K_hat.shape[0]
    A = np.eye(n) - K_hat
    R = A.T @ P @ A - P - P @ K_hat @ (K_hat - 2 * np.eye(n))
    return 0.5 * (R + R.T)


def paper_formula_residual(K_hat, P, E=None) -> float:
    """Residual of the paper's formula for a matrix K^.

    With ``E`` given: Delta V_true(E) - Delta V_paper(E). Without: the largest |eigenvalue| of
    :func:`paper_formula_residual_matrix`, i.e. max over unit E of |residual|."""
    if E is not None:
        return true_delta_V(K_hat, P, E) - paper_delta_V(K_hat, P, E)
    R = paper_formula_residual_matrix(K_hat, P)
    return float(np.max(np.abs(np.linalg.eigvalsh(R))))


def lyapunov_delta_V(A, P, E) -> float:
    """E^T (A^T P A - P) E."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    E = np.asarray(E, dtype=float).reshape(-1)
    return float(E @ (A.T @ P @ A - P) @ E)


@dataclass(frozen=True)
class MatrixILCResult:
    """Convergence of E_{t+1} = (I - Lambda K_h) E_t.

    ``converges`` iff ``spectral_radius`` < 1; then ``P`` (from A^T P A - P = -Q) is SPD and
    Delta V = -E^T Q E. ``P`` is None when the map does not converge (no SPD solution exists).
    ``paper_formula_residual_P_identity`` is max_|E|=1 |Delta V_true - Delta V_paper| for P = I.
    """

    A: np.ndarray
    K_hat: np.ndarray
    eigenvalues: np.ndarray
    spectral_radius: float
    converges: bool
    P: np.ndarray | None
    Q: np.ndarray
    P_min_eig: float
    paper_formula_residual_P_identity: float


def matrix_ilc_analysis(Lambda, K_h, Q=None) -> MatrixILCResult:
    """Spectral-radius verdict and Lyapunov certificate for a matrix K_h and Lambda."""
    K = _as_matrix(K_h, name="K_h")
    n = K.shape[0]
    Lam = _as_matrix(Lambda, n, name="lambda")
    if Lam.shape != K.shape:
        raise ConfigError(_WHERE, "lambda", Lam.shape, f"shape {K.shape} to match K_h")
    K_hat = Lam @ K
    A = np.eye(n) - K_hat
    eig = np.linalg.eigvals(A)
    rho = float(np.max(np.abs(eig)))
    Qm = np.eye(n) if Q is None else np.atleast_2d(np.asarray(Q, dtype=float))
    if rho < 1.0:
        P = lyapunov_P(A, Qm)
        pmin = float(np.min(np.linalg.eigvalsh(P)))
    else:
        P, pmin = None, float("nan")
    return MatrixILCResult(
        A=A,
        K_hat=K_hat,
        eigenvalues=eig,
        spectral_radius=rho,
        converges=rho < 1.0,
        P=P,
        Q=Qm,
        P_min_eig=pmin,
        paper_formula_residual_P_identity=paper_formula_residual(K_hat, np.eye(n)),
    )


@dataclass(frozen=True)
class NonCommutingCounterexample:
    """A convergent ILC where the paper's Eq. 17 (read with a matrix K^) is wrong.

    Per-axis learning rates Lambda = diag(0.1, 0.01) with a coupled human stiffness
    K_h = [[10, 6], [6, 10]] N/m give K^ = Lambda K_h non-symmetric (it does not commute with
    P = I in the sense the paper's algebra needs). The map converges (rho < 1), and the paper's
    formula E^T P K^(K^ - 2I) E is negative definite for P = I (``paper_form_max_eig`` < 0), i.e.
    it claims V = |E|^2 decreases every iteration; but for E = e_2 the true Delta V is positive
    (``delta_V_true`` > 0). With P from the discrete Lyapunov equation (Q = I) Delta V = -|E|^2 < 0
    exactly (``lyapunov_residual`` ~ 1e-16). P = Lambda^-1 makes the paper's formula exact here.
    """

    Lambda: np.ndarray
    K_h: np.ndarray
    K_hat: np.ndarray
    A: np.ndarray
    spectral_radius: float
    converges: bool
    E: np.ndarray
    P_paper: np.ndarray
    delta_V_true: float
    delta_V_paper: float
    residual: float
    paper_form_max_eig: float
    true_form_max_eig: float
    P_lyapunov: np.ndarray
    delta_V_lyapunov: float
    lyapunov_residual: float
    P_repaired: np.ndarray
    repaired_residual: float


def non_commuting_counterexample() -> NonCommutingCounterexample:
    """The concrete counterexample described in :class:`NonCommutingCounterexample`."""
    Lam = np.diag([0.1, 0.01])
    K = np.array([[10.0, 6.0], [6.0, 10.0]])
    K_hat = Lam @ K
    A = np.eye(2) - K_hat
    rho = spectral_radius(A)
    E = np.array([0.0, 1.0])
    P = np.eye(2)
    dv_true = true_delta_V(K_hat, P, E)
    dv_paper = paper_delta_V(K_hat, P, E)
    S_paper = P @ K_hat @ (K_hat - 2 * np.eye(2))
    S_true = A.T @ P @ A - P
    P_l = lyapunov_P(A, np.eye(2))
    dv_l = lyapunov_delta_V(A, P_l, E)
    P_r = np.linalg.inv(Lam)
    return NonCommutingCounterexample(
        Lambda=Lam,
        K_h=K,
        K_hat=K_hat,
        A=A,
        spectral_radius=rho,
        converges=rho < 1.0,
        E=E,
        P_paper=P,
        delta_V_true=dv_true,
        delta_V_paper=dv_paper,
        residual=dv_true - dv_paper,
        paper_form_max_eig=float(np.max(np.linalg.eigvalsh(0.5 * (S_paper + S_paper.T)))),
        true_form_max_eig=float(np.max(np.linalg.eigvalsh(0.5 * (S_true + S_true.T)))),
        P_lyapunov=P_l,
        delta_V_lyapunov=dv_l,
        lyapunov_residual=dv_l + float(E @ E),
        P_repaired=P_r,
        repaired_residual=paper_formula_residual(K_hat, P_r),
    )
