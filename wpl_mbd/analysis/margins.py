"""Stability margins of the physical interaction loop inside one ILC iteration (python-control).

Per Cartesian axis (all quantities scalar; the robot impedance is isotropic, so a coupled SPD
human stiffness decouples along its eigenvectors and each eigenvalue gives one such loop):

* Robot, paper Eq. 2-3 with e = X - X_r (X_r frozen for the loop analysis):
  ``H_e e'' + K_v e' + K_p e = F_h - F_cancel``; admittance ``Y(s) = 1 / (H_e s^2 + K_v s + K_p)``.
* Human arm, Eq. 4 extended to a mass-spring-damper attached to the end effector:
  ``F_h = -Z_h(s) X + F_vol``, ``Z_h(s) = m_h s^2 + d_h s + k_h`` (k_h is the paper's K_h).
* Force/torque sensor, in the *measured* force path only: ``S(s) = Pade_n(e^{-s tau})``
  [x ``1/(s/omega_f + 1)`` if a cutoff is given], ``tau = T_d + T_s/2``: transport delay T_d plus
  the sample-and-hold, modelled by its phase, the half-sample delay
  ``(1 - e^{-sT_s})/(sT_s) ~ e^{-sT_s/2}`` (its sinc magnitude roll-off, < 1 dB below a quarter
  of the sample rate, is neglected). The default Pade order 5 is odd on purpose: an odd order
  keeps ``S(j inf) = -1``, so ``|1 - S|`` reaches 2 at high frequency as for the true delay; an
  even order would make ``1 - S -> 0`` and hide the delay problem.

Modes and loop transfer functions (negative feedback, closed loop ``1 + L(s) = 0``):

* ``"compliant"``: finite K_p, K_v, the controller does *not* cancel F_h (robot impedance control,
  the paper's Sec. V baseline). The human acts on the robot mechanically, so the sensor is not in
  the physical loop: ``L_c(s) = Y(s) Z_h(s)``. With ``compliant_uses_measured_force=True`` (an
  admittance-rendered compliance that moves the robot from the *measured* force) the sensor
  enters: ``L_c(s) = Y(s) Z_h(s) S(s)``.
* ``"tracking"``: Eq. 3's controller cancels F_h with the measured force, so the robot sees the
  physical force minus the delayed/held measurement: ``H_e e'' + K_v e' + K_p e = (1 - S) F_h``
  and ``L_t(s) = Y(s) (1 - S(s)) Z_h(s)``. With a perfect sensor L_t = 0 (the human cannot move
  the robot); sensor delay makes ``1 - S`` non-zero and can destabilise.

Margins (:func:`loop_margins`) come from ``control.stability_margins`` (all crossovers), merged
with a dense-grid crossing search on the exact frequency response and refined by root finding
(the polynomial method can lose accuracy with high-order Pade factors). Conventions, as
python-control and the textbooks state them:

* every gain crossover (|L(j w)| = 1) is listed with the direction of |L| there ("falling":
  |L| decreases through 1 as w grows, "rising": it increases), its phase margin
  ``PM_i = 180 + arg L(j w_i)`` wrapped to (-180, 180] deg, and the delay ``T_i = lag_i / w_i``
  (``lag_i = PM_i`` taken in [0, 360) deg, in rad) at which a pure delay puts a closed-loop
  root on the imaginary axis at j w_i;
* ``phase_margin_deg``: the PM_i of smallest |PM_i| (python-control's choice);
* ``gain_margin``: factor (and dB) at the phase crossover closest to |L| = 1 in log scale;
* ``L_inf = |L(j inf)|`` (0 for a strictly proper loop);
* ``delay_margin_s``: the smallest extra loop delay that destabilises the closed loop. For a
  pure delay, ``1 + L(s) e^{-sT} = 0`` is of neutral type when L is biproper: for T > 0 it has a
  chain of roots with Re s -> ln(L_inf)/T, so when ``L_inf >= 1`` the loop is unstable for every
  T > 0 and ``delay_margin_s = 0`` (flagged in ``warning``). Otherwise, when the loop is stable
  at T = 0, the margin is the smallest T_i over the crossovers where the crossing root moves
  *into* the right half plane as T grows: sign Re(ds/dT) = sign(-d|L|/dw), i.e. the falling
  crossovers (Walton & Marshall, 1987). No falling crossover gives ``math.inf``.
  An already unstable loop gets 0.

No phase crossover (or one with |L| < 1e-9) gives ``gain_margin = math.inf``; no gain crossover
gives ``phase_margin_deg = math.inf``.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import control as ct
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ..errors import ConfigError

_WHERE = "<analysis>"

MODES = ("compliant", "tracking")

__all__ = [
    "MODES",
    "ForceSensor",
    "HumanArm",
    "Margins",
    "RobotImpedance",
    "closed_loop_poles",
    "critical_human_stiffness",
    "critical_sensor_delay",
    "delay_tf",
    "interaction_loop",
    "loop_margins",
    "mode_margins",
    "plot_bode",
    "plot_margin_sweep",
    "plot_nyquist",
    "robot_admittance",
    "sensor_transfer",
    "sweep_human_stiffness",
    "sweep_sensor_delay",
]


def _pos(name: str, v: float, allow_zero: bool = False) -> float:
    v = float(v)
    ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        raise ConfigError(_WHERE, name, v, ">= 0, finite" if allow_zero else "> 0, finite")
    return v


@dataclass(frozen=True)
class RobotImpedance:
    """Per-axis robot impedance of Eq. 3: H_e (kg), K_p (N/m), K_v (N s/m)."""

    mass_kg: float
    stiffness_N_per_m: float
    damping_Ns_per_m: float

    def __post_init__(self) -> None:
        _pos("robot.mass_kg", self.mass_kg)
        _pos("robot.stiffness_N_per_m", self.stiffness_N_per_m, allow_zero=True)
        _pos("robot.damping_Ns_per_m", self.damping_Ns_per_m, allow_zero=True)
        if self.stiffness_N_per_m == 0.0 and self.damping_Ns_per_m == 0.0:
            raise ConfigError(_WHERE, "robot.damping_Ns_per_m", 0.0, "> 0 when K_p = 0 (else a double integrator)")


@dataclass(frozen=True)
class HumanArm:
    """Human arm endpoint impedance (kg, N s/m, N/m).

    Rigid grip (``contact_stiffness_N_per_m = inf``, the default): Z_h = m_h s^2 + d_h s + k_h,
    the hand mass moves with the robot. Contact model (the msd human FMUs): the hand mass m_h is
    pulled by the arm spring-damper A = d_h s + k_h and touches the robot through the contact
    spring-damper C = d_c s + k_c, so Z_h = C (m_h s^2 + A) / (m_h s^2 + A + C)."""

    mass_kg: float = 1.5
    damping_Ns_per_m: float = 15.0
    stiffness_N_per_m: float = 10.0
    contact_stiffness_N_per_m: float = math.inf
    contact_damping_Ns_per_m: float = math.inf

    def __post_init__(self) -> None:
        _pos("human.mass_kg", self.mass_kg, allow_zero=True)
        _pos("human.damping_Ns_per_m", self.damping_Ns_per_m, allow_zero=True)
        _pos("human.stiffness_N_per_m", self.stiffness_N_per_m, allow_zero=True)
        kc, dc = float(self.contact_stiffness_N_per_m), float(self.contact_damping_Ns_per_m)
        if math.isinf(kc) != math.isinf(dc):
            raise ConfigError(
                _WHERE,
                "human.contact_damping_Ns_per_m",
                dc,
                "finite together with contact_stiffness_N_per_m (both inf = rigid grip)",
            )
        if not math.isinf(kc):
            _pos("human.contact_stiffness_N_per_m", kc)
            _pos("human.contact_damping_Ns_per_m", dc, allow_zero=True)

    @property
    def rigid(self) -> bool:
        return math.isinf(float(self.contact_stiffness_N_per_m))

    def with_stiffness(self, k: float) -> HumanArm:
        return dataclasses.replace(self, stiffness_N_per_m=float(k))

    def impedance(self) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) polynomials of Z_h(s), highest power first."""
        MA = np.array([self.mass_kg, self.damping_Ns_per_m, self.stiffness_N_per_m], dtype=float)
        if self.rigid:
            return _trim(MA), np.array([1.0])
        C = np.array([self.contact_damping_Ns_per_m, self.contact_stiffness_N_per_m], dtype=float)
        return _trim(np.polymul(C, MA)), _trim(np.polyadd(MA, C))


@dataclass(frozen=True)
class ForceSensor:
    """F/T sensor: output rate (Hz; math.inf = continuous), transport delay (s), Pade order,
    optional first-order low-pass cutoff (Hz)."""

    rate_Hz: float = 100.0
    delay_s: float = 0.010
    pade_order: int = 5
    cutoff_Hz: float | None = None

    def __post_init__(self) -> None:
        if not (float(self.rate_Hz) > 0.0):
            raise ConfigError(_WHERE, "sensor.rate_Hz", self.rate_Hz, "> 0 (math.inf for a continuous sensor)")
        _pos("sensor.delay_s", self.delay_s, allow_zero=True)
        if int(self.pade_order) != self.pade_order or not 1 <= int(self.pade_order) <= 10:
            raise ConfigError(_WHERE, "sensor.pade_order", self.pade_order, "an integer in 1..10 (3-5 recommended)")
        if self.cutoff_Hz is not None:
            _pos("sensor.cutoff_Hz", self.cutoff_Hz)

    @property
    def effective_delay_s(self) -> float:
        """Transport delay plus the half-sample delay of the sample-and-hold."""
        zoh = 0.0 if math.isinf(float(self.rate_Hz)) else 0.5 / float(self.rate_Hz)
        return float(self.delay_s) + zoh

    def with_delay(self, delay_s: float) -> ForceSensor:
        return ForceSensor(self.rate_Hz, float(delay_s), self.pade_order, self.cutoff_Hz)


# --------------------------------------------------------------------------------------------
# Transfer functions
# --------------------------------------------------------------------------------------------


def delay_tf(T: float, order: int = 5) -> ct.TransferFunction:
    """Pade approximation of e^{-sT} (``control.pade``); 1 for T = 0."""
    T = _pos("delay", T, allow_zero=True)
    if T == 0.0:
        return ct.tf([1.0], [1.0])
    num, den = ct.pade(T, int(order))
    return ct.tf(num, den)


def robot_admittance(robot: RobotImpedance) -> ct.TransferFunction:
    """Y(s) = X/F = 1 / (H_e s^2 + K_v s + K_p)."""
    return ct.tf([1.0], [robot.mass_kg, robot.damping_Ns_per_m, robot.stiffness_N_per_m])


def sensor_transfer(sensor: ForceSensor) -> ct.TransferFunction:
    """S(s): Pade of the effective delay (transport + half sample) [x first-order filter]."""
    S = delay_tf(sensor.effective_delay_s, sensor.pade_order)
    if sensor.cutoff_Hz is not None:
        wf = 2.0 * math.pi * float(sensor.cutoff_Hz)
        S = S * ct.tf([1.0], [1.0 / wf, 1.0])
    return S


def _poly(tf: ct.TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    return np.atleast_1d(np.squeeze(tf.num[0][0])), np.atleast_1d(np.squeeze(tf.den[0][0]))


def _trim(p: np.ndarray) -> np.ndarray:
    """Drop exactly-zero leading coefficients (small ones are genuine: Pade factors span ~1e13)."""
    p = np.atleast_1d(np.asarray(p, dtype=float))
    nz = np.nonzero(p != 0.0)[0]
    return p[nz[0] :] if nz.size else np.array([0.0])


def interaction_loop(
    mode: str, robot: RobotImpedance, human: HumanArm, sensor: ForceSensor, compliant_uses_measured_force: bool = False
) -> ct.TransferFunction:
    """Loop transfer function L(s) of the interaction loop (see the module docstring).

    compliant: ``Y Z_h`` (or ``Y Z_h S`` with ``compliant_uses_measured_force``);
    tracking: ``Y (1 - S) Z_h``. Built from polynomials (Z_h alone is improper); a common root at
    s = 0 (the zero of 1 - S against the admittance integrator when K_p = 0) is cancelled exactly.
    """
    if mode not in MODES:
        raise ConfigError(_WHERE, "mode", mode, f"one of {MODES}")
    dY = np.array([robot.mass_kg, robot.damping_Ns_per_m, robot.stiffness_N_per_m], dtype=float)
    Zn, Zd = human.impedance()
    nS, dS = _poly(sensor_transfer(sensor))
    if mode == "compliant":
        if compliant_uses_measured_force:
            num, den = np.polymul(Zn, nS), np.polymul(np.polymul(dY, Zd), dS)
        else:
            num, den = Zn, np.polymul(dY, Zd)
    else:
        one_minus = np.polysub(dS, nS)
        num, den = np.polymul(Zn, one_minus), np.polymul(np.polymul(dY, Zd), dS)
    return _tf(num, den)


def _tf(num, den) -> ct.TransferFunction:
    """num/den as a monic-denominator transfer function; exact zeros at s = 0 cancelled."""
    num, den = _trim(num), _trim(den)
    if np.all(num == 0.0):
        return ct.tf([0.0], [1.0])
    # exact cancellation of common roots at s = 0 (the zero of 1 - S against the admittance
    # integrator when K_p = 0); no numerical minreal, which misjudges Pade-scaled polynomials
    while num.size > 1 and den.size > 1 and num[-1] == 0.0 and den[-1] == 0.0:
        num, den = num[:-1], den[:-1]
    scale = den[0]
    return ct.tf(num / scale, den / scale)


def closed_loop_poles(L: ct.TransferFunction) -> np.ndarray:
    """Roots of den(L) + num(L) (unity negative feedback)."""
    n, d = _poly(L)
    return _scaled_roots(_trim(np.polyadd(d, n)))


def _scaled_roots(p: np.ndarray) -> np.ndarray:
    """np.roots after the substitution s = alpha s' that balances the coefficient magnitudes
    (Pade factors spread them over ~1e13)."""
    p = _trim(p)
    deg = p.size - 1
    if deg < 1:
        return np.array([])
    k0 = deg
    while k0 > 0 and p[k0] == 0.0:  # trailing zeros: roots at s = 0
        k0 -= 1
    zeros = np.zeros(deg - k0)
    q = p[: k0 + 1]
    if k0 < 1:
        return zeros.astype(complex)
    alpha = (abs(q[-1]) / abs(q[0])) ** (1.0 / k0)
    alpha = alpha if np.isfinite(alpha) and alpha > 0 else 1.0
    powers = alpha ** np.arange(k0, -1, -1, dtype=float)  # c_k alpha^k, highest degree first
    r = np.roots(q * powers / np.max(np.abs(q * powers))) * alpha
    return np.concatenate([r, zeros.astype(complex)])


def _is_stable(poles: np.ndarray) -> bool:
    if poles.size == 0:
        return True
    return bool(np.all(poles.real < -1e-9 * (1.0 + np.abs(poles))))


# --------------------------------------------------------------------------------------------
# Margins
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Crossover:
    """One gain crossover |L(j w)| = 1: frequency (rad/s), direction of |L| there ("falling" or
    "rising" as w grows), PM in (-180, 180] deg, the delay (s) that puts a root on the imaginary
    axis here, whether that root moves into the right half plane (``destabilising``), and whether
    the frequency is above the Nyquist frequency given to :func:`loop_margins`."""

    frequency_rad_s: float
    direction: str
    phase_margin_deg: float
    delay_margin_s: float
    destabilising: bool
    above_nyquist: bool = False


@dataclass(frozen=True)
class Margins:
    """Stability margins of one loop (see the module docstring for the conventions).

    Infinite margins are ``math.inf``; absent crossover frequencies are ``math.nan``.
    ``warning`` is empty unless the delay margin needs one (biproper loop with L_inf >= 1,
    or the margin comes from a crossover above the Nyquist frequency)."""

    gain_margin: float
    gain_margin_dB: float
    phase_margin_deg: float
    delay_margin_s: float
    gain_crossover_rad_s: float
    phase_crossover_rad_s: float
    stability_margin: float
    closed_loop_stable: bool
    open_loop_unstable_poles: int
    L_inf: float = 0.0
    crossovers: tuple = ()
    delay_crossover_rad_s: float = math.nan
    nyquist_rad_s: float = math.inf
    warning: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def _freq_grid(L: ct.TransferFunction, points_per_decade: int = 300) -> np.ndarray:
    n, d = _poly(L)
    roots = np.concatenate([_scaled_roots(n), _scaled_roots(d)])
    mags = np.abs(roots[np.abs(roots) > 1e-12]) if roots.size else np.array([1.0])
    if mags.size == 0:
        mags = np.array([1.0])
    lo = max(1e-5, 1e-3 * float(np.min(mags)))
    hi = min(1e8, 1e3 * float(np.max(mags)))
    dec = max(1.0, math.log10(hi / lo))
    return np.logspace(math.log10(lo), math.log10(hi), int(dec * points_per_decade))


def _resp(L: ct.TransferFunction, w) -> np.ndarray:
    n, d = _poly(L)
    s = 1j * np.asarray(w, dtype=float)
    return np.polyval(n, s) / np.polyval(d, s)


def _response_of(n: np.ndarray, d: np.ndarray):
    """w -> L(j w) for fixed polynomials (Horner, no re-reading of the transfer function)."""
    nl, dl = [float(c) for c in n], [float(c) for c in d]

    def scalar(x: float) -> complex:
        s, num, den = 1j * x, 0j, 0j
        for c in nl:
            num = num * s + c
        for c in dl:
            den = den * s + c
        return num / den

    def resp(w):
        w = np.asarray(w, dtype=float)
        if w.size == 1:  # root refinement: one point at a time
            return np.array([scalar(float(w.reshape(-1)[0]))]).reshape(w.shape)
        s = 1j * w
        num = np.full(s.shape, n[0], dtype=complex)
        for c in n[1:]:
            num = num * s + c
        den = np.full(s.shape, d[0], dtype=complex)
        for c in d[1:]:
            den = den * s + c
        return num / den

    return resp


def _refine_roots(f, w: np.ndarray, seeds: Sequence[float] | np.ndarray) -> list[float]:
    """Sign changes of f on the grid w, plus ct's seeds, refined with brentq; deduplicated."""
    vals = f(w)
    out: list[float] = []
    idx = np.nonzero(np.diff(np.sign(vals)) != 0)[0]
    brackets = [(w[i], w[i + 1]) for i in idx if np.isfinite(vals[i]) and np.isfinite(vals[i + 1])]
    for s in seeds:
        if np.isfinite(s) and s > 0:
            a, b = s * (1 - 1e-3), s * (1 + 1e-3)
            if np.sign(f(np.array([a]))[0]) != np.sign(f(np.array([b]))[0]):
                brackets.append((a, b))
    for a, b in brackets:
        try:
            r = brentq(lambda x: float(f(np.array([x]))[0]), a, b, xtol=1e-14, rtol=1e-12)
        except ValueError:
            continue
        if not any(abs(r - o) <= 1e-7 * max(1.0, o) for o in out):
            out.append(r)
    return sorted(out)


def _wrap_pm(angle_deg: float) -> float:
    """180 + angle, wrapped to (-180, 180] deg."""
    pm = math.remainder(180.0 + float(angle_deg), 360.0)
    return 180.0 if pm == -180.0 else pm


def loop_margins(L: ct.TransferFunction, nyquist_rad_s: float = math.inf) -> Margins:
    """Gain, phase, delay and stability margins of a SISO loop L(s) (negative feedback).

    ``nyquist_rad_s``: the Nyquist frequency of the sampled signal in the loop; crossovers above
    it are marked ``above_nyquist`` and a margin taken from one carries a warning."""
    n, d = _poly(L)
    if np.all(n == 0.0):
        return Margins(
            math.inf, math.inf, math.inf, math.inf, math.nan, math.nan, 1.0, True, 0, nyquist_rad_s=nyquist_rad_s
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            gm_ct, pm_ct, sm_ct, wpc_ct, wgc_ct, wms_ct = ct.stability_margins(L, returnall=True)
        except Exception:  # pragma: no cover - fall back to the grid search only
            wpc_ct, wgc_ct = np.array([]), np.array([])
    w = _freq_grid(L)
    _resp = _response_of(n, d)  # noqa: N806 - local fast version of the module's _resp(w)
    # gain crossovers: |L| = 1
    wgc = _refine_roots(lambda x: np.log(np.abs(_resp(x))), w, np.atleast_1d(wgc_ct))
    # phase crossovers: Im L = 0 with Re L < 0 (python-control's angle(-L) = 0)
    wpc_all = _refine_roots(lambda x: np.angle(-_resp(x)), w, np.atleast_1d(wpc_ct))
    wpc = []
    for x in wpc_all:
        r = _resp(np.array([x]))[0]
        if r.real < 0 and abs(r.imag) <= 1e-6 * abs(r) and abs(r) > 1e-9:
            wpc.append(x)
    if wpc:
        gms = np.array([1.0 / abs(_resp(np.array([x]))[0]) for x in wpc])
        i = int(np.argmin(np.abs(np.log(gms))))
        gm, w_pc = float(gms[i]), float(wpc[i])
    else:
        gm, w_pc = math.inf, math.nan
    poles_cl = closed_loop_poles(L)
    stable = _is_stable(poles_cl)
    L_inf = float(abs(n[0] / d[0])) if n.size == d.size else 0.0
    crossings = []
    for x in wgc:
        ang = float(np.angle(_resp(np.array([x]))[0], deg=True))
        pm = _wrap_pm(ang)
        lag = math.radians(pm % 360.0)
        eps = 1e-6 * x
        slope = math.log(abs(_resp(np.array([x + eps]))[0])) - math.log(abs(_resp(np.array([x - eps]))[0]))
        falling = slope < 0
        crossings.append(
            Crossover(
                frequency_rad_s=float(x),
                direction="falling" if falling else "rising",
                phase_margin_deg=pm,
                delay_margin_s=lag / x,
                destabilising=bool(falling),
                above_nyquist=bool(x > nyquist_rad_s),
            )
        )
    warn = ""
    if crossings:
        i = int(np.argmin([abs(c.phase_margin_deg) for c in crossings]))
        pm, w_gc = crossings[i].phase_margin_deg, crossings[i].frequency_rad_s
    else:
        pm, w_gc = math.inf, math.nan
    w_dm = math.nan
    if not stable:
        dm = 0.0
        warn = "closed loop unstable without extra delay: delay margin 0"
    elif L_inf >= 1.0:
        dm = 0.0
        warn = (
            f"DELAY MARGIN 0: biproper loop with |L(j inf)| = {L_inf:.4g} >= 1; any delay T > 0 gives a "
            f"neutral-type loop with roots near Re s = ln({L_inf:.4g})/T >= 0 (unstable for every delay)"
        )
    else:
        dest = [c for c in crossings if c.destabilising]
        if dest:
            c = min(dest, key=lambda c: c.delay_margin_s)
            dm, w_dm = c.delay_margin_s, c.frequency_rad_s
            if c.above_nyquist:
                warn = (
                    f"delay margin from a crossover at {w_dm:.4g} rad/s, above the sampled signal's Nyquist "
                    f"frequency {nyquist_rad_s:.4g} rad/s: the continuous-time model does not hold there"
                )
        else:
            dm = math.inf
    if not warn and any(c.above_nyquist for c in crossings):
        warn = (
            f"crossover(s) above the Nyquist frequency {nyquist_rad_s:.4g} rad/s: "
            + ", ".join(f"{c.frequency_rad_s:.4g}" for c in crossings if c.above_nyquist)
            + " rad/s; continuous-time margins there are not valid for the sampled loop"
        )
    # stability margin min |1 + L|
    dist = np.abs(1.0 + _resp(w))
    j = int(np.argmin(dist))
    lo, hi = w[max(j - 1, 0)], w[min(j + 1, w.size - 1)]
    if hi > lo:
        res = minimize_scalar(lambda x: abs(1.0 + _resp(np.array([x]))[0]), bounds=(lo, hi), method="bounded")
        sm = float(min(dist[j], res.fun))
    else:
        sm = float(dist[j])
    sm = float(min(sm, abs(1.0 + (n[0] / d[0] if n.size == d.size else 0.0))))  # omega -> inf
    ol_unstable = int(np.sum(_scaled_roots(d).real > 1e-9)) if d.size > 1 else 0
    gm_db = 20.0 * math.log10(gm) if math.isfinite(gm) else math.inf
    return Margins(
        gain_margin=gm,
        gain_margin_dB=gm_db,
        phase_margin_deg=pm,
        delay_margin_s=dm,
        gain_crossover_rad_s=w_gc,
        phase_crossover_rad_s=w_pc,
        stability_margin=sm,
        closed_loop_stable=stable,
        open_loop_unstable_poles=ol_unstable,
        L_inf=L_inf,
        crossovers=tuple(crossings),
        delay_crossover_rad_s=w_dm,
        nyquist_rad_s=nyquist_rad_s,
        warning=warn,
    )


def mode_margins(
    mode: str, robot: RobotImpedance, human: HumanArm, sensor: ForceSensor, compliant_uses_measured_force: bool = False
) -> Margins:
    """:func:`loop_margins` of :func:`interaction_loop`."""
    return loop_margins(interaction_loop(mode, robot, human, sensor, compliant_uses_measured_force))


def sweep_human_stiffness(
    mode: str,
    robot: RobotImpedance,
    human: HumanArm,
    sensor: ForceSensor,
    k_values: Sequence[float] | np.ndarray,
    compliant_uses_measured_force: bool = False,
) -> list[Margins]:
    """Margins for each human stiffness k_h in ``k_values`` (N/m)."""
    return [mode_margins(mode, robot, human.with_stiffness(k), sensor, compliant_uses_measured_force) for k in k_values]


def sweep_sensor_delay(
    mode: str,
    robot: RobotImpedance,
    human: HumanArm,
    sensor: ForceSensor,
    delays_s: Sequence[float] | np.ndarray,
    compliant_uses_measured_force: bool = False,
) -> list[Margins]:
    """Margins for each sensor transport delay in ``delays_s`` (s; the half-sample hold is added)."""
    return [mode_margins(mode, robot, human, sensor.with_delay(t), compliant_uses_measured_force) for t in delays_s]


def _first_unstable(stable_at, xs: np.ndarray, bisect_iter: int = 40) -> float:
    prev = None
    for x in xs:
        if not stable_at(x):
            if prev is None:
                return float(x)
            a, b = prev, x
            for _ in range(bisect_iter):
                m = 0.5 * (a + b)
                if stable_at(m):
                    a = m
                else:
                    b = m
            return float(b)
        prev = x
    return math.inf


def critical_sensor_delay(
    mode: str,
    robot: RobotImpedance,
    human: HumanArm,
    sensor: ForceSensor,
    max_delay_s: float = 0.5,
    n_grid: int = 101,
    compliant_uses_measured_force: bool = False,
) -> float:
    """Smallest sensor transport delay (s) at which the closed interaction loop is unstable
    (grid scan then bisection, Pade model); ``math.inf`` if stable up to ``max_delay_s``."""

    def ok(t: float) -> bool:
        return _is_stable(
            closed_loop_poles(interaction_loop(mode, robot, human, sensor.with_delay(t), compliant_uses_measured_force))
        )

    return _first_unstable(ok, np.linspace(0.0, float(max_delay_s), int(n_grid)))


def critical_human_stiffness(
    mode: str,
    robot: RobotImpedance,
    human: HumanArm,
    sensor: ForceSensor,
    k_max: float = 1e5,
    n_grid: int = 121,
    compliant_uses_measured_force: bool = False,
) -> float:
    """Smallest human stiffness k_h (N/m, scanned on a log grid from 1 N/m) that destabilises
    the loop; ``math.inf`` if stable up to ``k_max``."""

    def ok(k: float) -> bool:
        return _is_stable(
            closed_loop_poles(
                interaction_loop(mode, robot, human.with_stiffness(k), sensor, compliant_uses_measured_force)
            )
        )

    return _first_unstable(ok, np.logspace(0.0, math.log10(float(k_max)), int(n_grid)))


# --------------------------------------------------------------------------------------------
# Figures (matplotlib object API with the Agg canvas: no global backend change)
# --------------------------------------------------------------------------------------------


def _new_figure(nrows: int = 1, ncols: int = 1, figsize=(7.0, 5.0)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _fmt(v: float, unit: str = "") -> str:
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    if isinstance(v, float) and math.isnan(v):
        return "n/a"
    return f"{v:.3g}{unit}"


def plot_bode(L: ct.TransferFunction, path, title: str = "", margins: Margins | None = None) -> Path:
    """Bode magnitude (dB) and phase (deg) of L with the crossovers marked; saved as PNG."""
    m = margins or loop_margins(L)
    w = _freq_grid(L, 100)
    r = _resp(L, w)
    fig, ax = _new_figure(2, 1, (7.0, 6.0))
    mag = 20 * np.log10(np.maximum(np.abs(r), 1e-300))
    ph = np.degrees(np.unwrap(np.angle(r)))
    ax[0, 0].semilogx(w, mag)
    ax[0, 0].axhline(0.0, color="k", lw=0.6)
    ax[0, 0].set_ylabel("|L| [dB]")
    ax[1, 0].semilogx(w, ph)
    ax[1, 0].set_ylabel("arg L [deg]")
    ax[1, 0].set_xlabel("omega [rad/s]")
    lo_ph, hi_ph = float(np.min(ph)), float(np.max(ph))
    for k in range(int(math.floor((lo_ph - 180.0) / 360.0)), int(math.ceil((hi_ph + 180.0) / 360.0)) + 1):
        y = -180.0 + 360.0 * k
        if lo_ph - 90.0 <= y <= hi_ph + 90.0:
            ax[1, 0].axhline(y, color="k", lw=0.4, ls=":")
    if math.isfinite(m.gain_crossover_rad_s):
        for a in ax[:, 0]:
            a.axvline(m.gain_crossover_rad_s, color="g", ls="--", lw=0.8)
    if math.isfinite(m.phase_crossover_rad_s):
        for a in ax[:, 0]:
            a.axvline(m.phase_crossover_rad_s, color="r", ls="--", lw=0.8)
    ax[0, 0].set_title(
        f"{title}\nGM {_fmt(m.gain_margin_dB, ' dB')}, PM {_fmt(m.phase_margin_deg, ' deg')}, "
        f"DM {_fmt(m.delay_margin_s, ' s')}",
        fontsize=9,
    )
    for a in ax[:, 0]:
        a.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


def plot_nyquist(L: ct.TransferFunction, path, title: str = "", margins: Margins | None = None) -> Path:
    """Nyquist plot of L(j omega), omega in (-inf, inf), with -1 and the unit circle; PNG."""
    m = margins or loop_margins(L)
    w = _freq_grid(L, 100)
    r = _resp(L, w)
    fig, ax = _new_figure(1, 1, (6.0, 6.0))
    a = ax[0, 0]
    finite = np.isfinite(r) & (np.abs(r) < 1e3)
    a.plot(r.real[finite], r.imag[finite], "b-", lw=1.0, label="omega > 0")
    a.plot(r.real[finite], -r.imag[finite], "b--", lw=0.6, label="omega < 0")
    t = np.linspace(0, 2 * np.pi, 200)
    a.plot(np.cos(t), np.sin(t), "k:", lw=0.5)
    a.plot([-1], [0], "r+", ms=12, mew=2)
    rr = np.abs(r[finite])
    lim = max(1.5, min(10.0, 1.1 * float(np.max(rr)) if rr.size else 1.5))
    a.set_xlim(-lim, lim)
    a.set_ylim(-lim, lim)
    a.set_aspect("equal")
    a.grid(True, lw=0.3)
    a.set_xlabel("Re L")
    a.set_ylabel("Im L")
    a.legend(fontsize=8, loc="upper right")
    a.set_title(f"{title}\nstability margin min|1+L| = {_fmt(m.stability_margin)}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


def plot_margin_sweep(
    x: Sequence[float] | np.ndarray,
    margins: dict[str, list[Margins]],
    path,
    xlabel: str,
    title: str = "",
    logx: bool = True,
) -> Path:
    """Gain margin (dB), phase margin (deg) and delay margin (s) vs a swept parameter,
    one line per entry of ``margins``; infinite values are drawn as open markers on a common
    "inf" row at the top of each panel."""
    fig, ax = _new_figure(3, 1, (7.0, 8.5))
    fields = [
        ("gain_margin_dB", "GM [dB]"),
        ("phase_margin_deg", "PM [deg]"),
        ("delay_margin_s", "DM [s] (0: every delay destabilises)"),
    ]
    x = np.asarray(x, dtype=float)
    for k, (f, lab) in enumerate(fields):
        a = ax[k, 0]
        ys = {name: np.array([getattr(mm, f) for mm in ms], dtype=float) for name, ms in margins.items()}
        finite_all = np.concatenate([y[np.isfinite(y)] for y in ys.values()] + [np.array([])])
        if f == "delay_margin_s":
            pos = finite_all[finite_all > 0]
            top = (float(np.max(pos)) * 3.0) if pos.size else 1.0
        else:
            hi = float(np.max(finite_all)) if finite_all.size else 1.0
            lo = float(np.min(finite_all)) if finite_all.size else 0.0
            top = hi + 0.15 * max(hi - lo, 1.0)
        any_inf = False
        for name, y in ys.items():
            fin = np.isfinite(y)
            line = a.plot(x[fin], y[fin], ".-", label=name)[0]
            inf = np.isinf(y) & (y > 0)
            if inf.any():
                any_inf = True
                a.plot(x[inf], np.full(inf.sum(), top), "o", mfc="none", color=line.get_color())
        if any_inf:
            a.axhline(top, color="0.6", lw=0.5, ls=":")
            a.annotate(
                "inf",
                xy=(1.0, top),
                xycoords=("axes fraction", "data"),
                xytext=(3, 0),
                textcoords="offset points",
                va="center",
                fontsize=8,
            )
        if logx:
            a.set_xscale("log")
        a.set_ylabel(lab)
        a.grid(True, which="both", lw=0.3)
        a.legend(fontsize=7)
    ax[-1, 0].set_xlabel(xlabel)
    ax[0, 0].set_title(title + ("\n" if title else "") + "open circles on the dotted row: infinite margin", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path
