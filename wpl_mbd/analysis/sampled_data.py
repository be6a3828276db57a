"""Exact sampled-data model of the interaction loop as it runs: 1 kHz control, the F/T sensor's
sample-and-hold, delays in samples.

Per axis, the continuous plant (robot end-effector mass H_e, the human model of
:class:`~.margins.HumanArm`, the contact continuous) has input u, the robot's task force, held
over each control step h (zero-order hold: the DART Sawyer computes its law once per 1 ms step),
and outputs X, V and the human force F_h. Its exact discretisation (matrix exponential) gives
x_{k+1} = Ad x_k + Bd u_k, F_k = Cf x_k + Df u_k. The loop, step k:

* the sensor (ft_sensor FMU semantics): at steps k with k h a multiple of 1/rate it takes the
  sample F(k h - tau) from the forces of steps <= k - 1 (linear interpolation; the last one when
  tau < h) and holds it: Fm_k;
* the robot: u_k = -K_p X_{k-d} - K_v V_{k-d} - c Fm_k, with d the robot-force delay in samples
  and c = 1 in tracking mode (the measured force is cancelled), 0 in compliant mode.

The step maps are linear, Phi_k (a sample step or a hold step); over one sensor period of
n = round(1 / (rate h)) steps the monodromy matrix M = Phi_{n-1} ... Phi_0. The loop is
stable iff rho(M) < 1; ``spectral_radius`` is rho(M)^(1/n), per control step. Margins of this
model: the gain factor on the delayed path (impedance force or cancelled measurement) at which
rho reaches 1, and the critical delay in samples (the first integer delay with rho >= 1).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ConfigError
from .margins import HumanArm, RobotImpedance

_WHERE = "<sampled-data analysis>"


def continuous_plant(robot: RobotImpedance, human: HumanArm):
    """(A, B, C, D) with input u (N) and outputs [X, V, F_h] (m, m/s, N); see the module docstring."""
    H = robot.mass_kg
    m, d, k = human.mass_kg, human.damping_Ns_per_m, human.stiffness_N_per_m
    if human.rigid:  # (H + m) a = u - d V - k X; F_h = -(m a + d V + k X)
        M = H + m
        A = np.array([[0.0, 1.0], [-k / M, -d / M]])
        B = np.array([[0.0], [1.0 / M]])
        C = np.array([[1.0, 0.0], [0.0, 1.0], [-(k - m * k / M), -(d - m * d / M)]])
        D = np.array([[0.0], [0.0], [-m / M]])
        return A, B, C, D
    kc, dc = human.contact_stiffness_N_per_m, human.contact_damping_Ns_per_m
    # states X, V, x_a, v_a; F_c = kc (x_a - X) + dc (v_a - V); H a = u + F_c; m a_a = -k x_a - d v_a - F_c
    Fc = np.array([-kc, -dc, kc, dc])
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1] = Fc / H
    A[3] = (np.array([0.0, 0.0, -k, -d]) - Fc) / m
    B = np.array([[0.0], [1.0 / H], [0.0], [0.0]])
    C = np.vstack([[1.0, 0, 0, 0], [0, 1.0, 0, 0], Fc])
    D = np.zeros((3, 1))
    return A, B, C, D


def zoh(A, B, h: float):
    """Exact zero-order-hold discretisation (Ad, Bd)."""
    n, m = A.shape[0], B.shape[1]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    return E[:n, :n], E[:n, n:]


EXCHANGES = ("continuous", "cosim")


@functools.lru_cache(maxsize=64)
def _discrete_plant(robot: RobotImpedance, human: HumanArm, h: float, exchange: str = "continuous"):
    """(Ad, Bd, C, D). ``exchange="continuous"``: the contact acts continuously (the physical arm);
    ``"cosim"``: the robot and the human exchange position, velocity and force once per step h,
    each held over the step, as the co-simulation master does (a massless or contact-model human),
    and the robot's task motion advances as DART's semi-implicit Euler step does."""
    A, B, C, D = continuous_plant(robot, human)
    if exchange == "continuous" or (human.rigid and human.mass_kg > 0):
        Ad, Bd = zoh(A, B, h)
        return Ad, Bd, C, D
    H = robot.mass_kg
    # the robot as DART integrates it (semi-implicit Euler: v+ = v + h a, x+ = x + h v+)
    Adr, Bdr = np.array([[1.0, h], [0.0, 1.0]]), np.array([[h * h / H], [h / H]])
    if human.rigid:  # a spring(-damper) without mass: F_k = -k X_k - d V_k, held
        Ad = Adr + Bdr @ C[2:3, :]
        return Ad, Bdr, C, D
    m, k, d = human.mass_kg, human.stiffness_N_per_m, human.damping_Ns_per_m
    kc, dc = human.contact_stiffness_N_per_m, human.contact_damping_Ns_per_m
    Adh, Bdh = zoh(np.array([[0.0, 1.0], [-(k + kc) / m, -(d + dc) / m]]), np.array([[0.0, 0.0], [kc / m, dc / m]]), h)
    Ad = np.zeros((4, 4))
    Ad[:2, :2], Ad[2:, 2:] = Adr, Adh
    Ad[:2] += Bdr @ C[2:3, :]  # the robot feels F_k, held
    Ad[2:, :2] += Bdh  # the hand sees X_k, V_k, held
    Bd = np.vstack([Bdr, np.zeros((2, 1))])
    return Ad, Bd, C, D


@dataclass(frozen=True)
class SampledLoop:
    """The loop of the module docstring; ``robot_delay_samples`` d, ``sensor_delay_s`` tau."""

    robot: RobotImpedance
    human: HumanArm
    mode: str = "compliant"
    control_period_s: float = 0.001
    sensor_rate_Hz: float = 100.0
    sensor_delay_s: float = 0.0
    robot_delay_samples: int = 0
    measured_gain: float = 1.0
    impedance_gain: float = 1.0
    exchange: str = "continuous"

    def __post_init__(self) -> None:
        if self.mode not in ("compliant", "tracking"):
            raise ConfigError(_WHERE, "mode", self.mode, '"compliant" or "tracking"')
        n = self.control_period_s * self.sensor_rate_Hz
        if not (self.control_period_s > 0 and self.sensor_rate_Hz > 0) or abs(1 / n - round(1 / n)) > 1e-9:
            raise ConfigError(
                _WHERE,
                "sensor_rate_Hz",
                self.sensor_rate_Hz,
                f"a rate whose period is a whole number of control steps of {self.control_period_s} s",
            )
        if int(self.robot_delay_samples) != self.robot_delay_samples or self.robot_delay_samples < 0:
            raise ConfigError(_WHERE, "robot_delay_samples", self.robot_delay_samples, "an integer >= 0")
        if self.exchange not in EXCHANGES:
            raise ConfigError(_WHERE, "exchange", self.exchange, f"one of {EXCHANGES}")
        if not self.sensor_delay_s >= 0:
            raise ConfigError(_WHERE, "sensor_delay_s", self.sensor_delay_s, ">= 0 s")

    @property
    def period_steps(self) -> int:
        return int(round(1.0 / (self.control_period_s * self.sensor_rate_Hz)))

    def monodromy(self) -> np.ndarray:
        """M over one sensor period (one step when the sensor is not in the loop)."""
        return self._period_map(broken=False)[0]

    def open_loop(self):
        """(A, B, C, D, dt) of the loop broken where it is time-invariant at one rate, sign chosen
        so that the closed loop is 1 + L = 0 (negative feedback, python-control's convention):

        * tracking: at the sensor's output (the held measured force), dt = 1 / sensor rate; the
          input is the held value over one sensor period, the output the next sample (what the
          measurement cancellation feeds back, times ``measured_gain``);
        * compliant: at the robot's impedance force, dt = the control period; input the force
          applied this step, output the impedance force the law computes (delayed by d samples).
        The closed loop A + B C reproduces the monodromy's nonzero eigenvalues."""
        M, sl = self._period_map(broken=True)
        keep = np.array([i for i in range(M.shape[0]) if i != sl["input"]])
        A = M[np.ix_(keep, keep)]
        B = M[keep, sl["input"]][:, None]
        C = sl["output"][keep][None, :]
        dt = self.control_period_s * (self.period_steps if self.mode == "tracking" else 1)
        return A, -B, C, np.zeros((1, 1)), dt

    def _period_map(self, broken: bool):
        h = self.control_period_s
        Ad, Bd, C, D = _discrete_plant(self.robot, self.human, h, self.exchange)
        n = Ad.shape[0]
        dr = int(self.robot_delay_samples)
        sensed = self.mode == "tracking"
        tau = self.sensor_delay_s / h  # in steps
        nf = (int(math.floor(max(tau, 1.0))) + 1) if sensed else 0  # past forces F_{k-1} .. F_{k-nf}
        # state: [x (n), impedance-force history w_{k-1} .. w_{k-dr}, F history nf, Fm_{k-1}]
        ix = slice(0, n)
        ih = n
        iF = n + dr
        im = iF + nf
        N = im + (1 if sensed else 0)
        kp, kv = self.robot.stiffness_N_per_m, self.robot.damping_Ns_per_m
        w_now = np.zeros(N)  # w_k = -g (K_p X_k + K_v V_k)
        w_now[ix] = -self.impedance_gain * (kp * C[0] + kv * C[1])
        shift = np.zeros((N, N))
        if dr > 0:
            shift[ih] = w_now
            idx = np.arange(1, dr)
            shift[ih + idx, ih + idx - 1] = 1.0
        if nf > 1:
            idx = np.arange(1, nf)
            shift[iF + idx, iF + idx - 1] = 1.0

        sample_row = np.zeros(N)
        if sensed:  # F(k - tau) from F_{k-1}, ...: F_{k-i} at column iF + i - 1
            j = max(tau, 1.0)
            lo = int(math.floor(j))
            f = j - lo
            sample_row[iF + lo - 1] += 1.0 - f
            if f > 0:
                sample_row[iF + lo] += f
        if dr == 0:
            w_applied = w_now
        else:
            w_applied = np.zeros(N)
            w_applied[ih + dr - 1] = 1.0
        brk_comp = broken and not sensed
        if brk_comp:  # an extra state slot holds the applied impedance force (the input)
            N += 1
            grow = lambda v: np.concatenate([v, [0.0]])  # noqa: E731
            w_now, w_applied = grow(w_now), grow(w_applied)
            shift = np.pad(shift, ((0, 1), (0, 1)))
            if dr > 0:
                shift[ih] = w_now
            shift[N - 1, N - 1] = 1.0

        def step(sample: bool) -> np.ndarray:
            Fm = np.zeros(N)
            if sensed:
                if sample and not broken:
                    Fm = sample_row.copy()
                else:
                    Fm[im] = 1.0
            w = w_applied
            if brk_comp:
                w = np.zeros(N)
                w[N - 1] = 1.0
            u = w - self.measured_gain * Fm if sensed else w
            Phi = shift.copy()
            Phi[ix, ix] = Ad
            Phi[ix] += np.outer(Bd[:, 0], u)
            if nf:
                Fk = np.zeros(N)
                Fk[ix] = C[2]
                Phi[iF] = Fk + D[2, 0] * u
            if sensed:
                Phi[im] = Fm
            return Phi

        period = self.period_steps if sensed else 1
        M = np.eye(N)
        for k in range(period):
            M = step(sensed and k == 0) @ M
        if not broken:
            return M, None
        if sensed:  # input: the held value (slot im); output: the next sample, times the gain sign in u
            return M, {"input": im, "output": sample_row}
        # input slot N - 1; output: the impedance force the law computes and applies d steps later
        return M, {"input": N - 1, "output": w_applied.copy()}

    def spectral_radius(self) -> float:
        """rho(M)^(1/period): per control step; < 1 iff the loop is stable."""
        rho = float(np.max(np.abs(np.linalg.eigvals(self.monodromy()))))
        period = self.period_steps if self.mode == "tracking" else 1
        return rho ** (1.0 / period)

    def stable(self) -> bool:
        return self.spectral_radius() < 1.0

    def with_(self, **kw) -> SampledLoop:
        import dataclasses

        return dataclasses.replace(self, **kw)


def _first_unstable_int(stable_at, hi: int, n_grid: int = 16) -> int | None:
    """Smallest integer d in [0, hi] with ``not stable_at(d)``: a grid of ``n_grid`` points, then
    bisection inside the first unstable interval (a stability window narrower than the grid
    spacing would be missed; the spacing is reported with the result)."""
    grid = sorted({int(round(x)) for x in np.linspace(0, hi, n_grid)})
    prev = None
    for d in grid:
        if not stable_at(d):
            if prev is None:
                return d
            a, b = prev, d  # stable at a, unstable at b
            while b - a > 1:
                m = (a + b) // 2
                if stable_at(m):
                    a = m
                else:
                    b = m
            return b
        prev = d
    return None


def critical_robot_delay_samples(loop: SampledLoop, max_samples: int = 300) -> int | None:
    """Smallest robot-force delay d (samples) with rho >= 1; None if stable up to ``max_samples``."""
    return _first_unstable_int(lambda d: loop.with_(robot_delay_samples=d).stable(), max_samples)


def critical_sensor_delay_s(loop: SampledLoop, max_delay_s: float = 0.1) -> float | None:
    """Smallest sensor delay (whole control samples, s) with rho >= 1 (tracking mode); None if none."""
    h = loop.control_period_s
    d = _first_unstable_int(lambda d: loop.with_(sensor_delay_s=d * h).stable(), int(round(max_delay_s / h)))
    return None if d is None else d * h


def critical_sensor_delay_fine_s(loop: SampledLoop, max_delay_s: float = 0.1, iterations: int = 10) -> float | None:
    """:func:`critical_sensor_delay_s` refined between whole samples (the sensor interpolates)."""
    crit = critical_sensor_delay_s(loop, max_delay_s)
    if crit is None or crit == 0.0:
        return crit
    lo, hi = crit - loop.control_period_s, crit
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if loop.with_(sensor_delay_s=mid).stable():
            lo = mid
        else:
            hi = mid
    return hi


def gain_margin(loop: SampledLoop, which: str, hi: float = 1e3) -> float:
    """Factor on the impedance force (``which="impedance"``) or on the cancelled measurement
    (``"measured"``) at which rho reaches 1 (bisection; ``math.inf`` if stable up to ``hi``)."""
    key = {"impedance": "impedance_gain", "measured": "measured_gain"}[which]
    if not loop.with_(**{key: hi}).stable():
        lo, up = 1.0, hi
        if not loop.stable():
            return 1.0
        for _ in range(30):
            mid = math.sqrt(lo * up)
            if loop.with_(**{key: mid}).stable():
                lo = mid
            else:
                up = mid
        return up
    return math.inf


def sampled_data_summary(
    robot: RobotImpedance,
    human: HumanArm,
    mode: str,
    control_period_s: float,
    sensor_rate_Hz: float,
    sensor_delay_s: float,
    robot_delay_samples: int = 0,
) -> dict:
    """Spectral radius, gain margins and critical delays (samples and s) of one loop."""
    loop = SampledLoop(
        robot,
        human,
        mode,
        control_period_s,
        sensor_rate_Hz,
        sensor_delay_s if mode == "tracking" else 0.0,
        robot_delay_samples,
    )
    rho = loop.spectral_radius()
    d_crit = critical_robot_delay_samples(loop)
    out = {
        "mode": mode,
        "control_period_s": control_period_s,
        "sensor_rate_Hz": sensor_rate_Hz,
        "sensor_in_loop": mode == "tracking",
        "sensor_delay_s": sensor_delay_s if mode == "tracking" else None,
        "robot_delay_samples": robot_delay_samples,
        "spectral_radius_per_step": rho,
        "stable": rho < 1.0,
        "impedance_gain_margin": gain_margin(loop, "impedance"),
        "critical_robot_delay_samples": d_crit,
        "critical_robot_delay_s": None if d_crit is None else d_crit * control_period_s,
        "robot_delay_margin_samples": None if d_crit is None else max(0, d_crit - 1 - robot_delay_samples),
    }
    from .sampled_margins import discrete_margins

    dmg = discrete_margins(loop)
    out["loop_broken_at"] = dmg["broken_at"]
    out["phase_margin_deg"] = dmg["phase_margin_deg"]
    out["crossover_rad_s"] = dmg["crossover_rad_s"]
    out["nyquist_of_broken_rate_rad_s"] = dmg["nyquist_rad_s"]
    out["discrete_margins"] = dmg
    if mode == "tracking":
        out["measured_gain_margin"] = gain_margin(loop, "measured")
        crit = critical_sensor_delay_s(loop)
        out["critical_sensor_delay_s"] = crit
        out["critical_sensor_delay_samples"] = None if crit is None else int(round(crit / control_period_s))
    return out
