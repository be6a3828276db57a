"""Phase, gain and delay margins of the exact sampled-data loop (:mod:`.sampled_data`), from its
discrete frequency response L(e^(j w T)) at the rate where the loop is broken
(:meth:`~.sampled_data.SampledLoop.open_loop`: the sensor's output in tracking mode, T = 1/rate;
the robot's impedance force in compliant mode, T = the control period).

Conventions (python-control's ``stability_margins`` on ``control.ss(A, B, C, D, dt)``):
closed loop 1 + L = 0; PM = (angle L mod 360) - 180 deg at each gain crossover |L| = 1 for
0 < w <= pi/T (the Nyquist frequency of the broken rate); the headline PM is the one of smallest
magnitude; GM = 1/|L| where L is real and negative (including w = 0 and w = pi/T, z = -1,
which python-control's polynomial search does not report at the Nyquist end); the headline GM is
the one closest to 1 in log (python-control's choice). An extra delay of d samples at the break
multiplies L by z^-d = e^(-j w T d): at a crossover where |L| falls through 1 (a closed-loop root
moves out of the unit circle when the phase lag grows) it reaches -1 when w T d = (PM mod 360)
in rad, so ``delay_margin_samples`` = min over falling crossovers of (PM mod 360)/(w T), in
samples of the broken rate (fractional; the first destabilising whole number of samples is the
next integer when the crossing is unique)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from .sampled_data import SampledLoop


def frequency_response(A, B, C, D, dt: float, w: np.ndarray) -> np.ndarray:
    """L(e^(j w dt)) of a single-input single-output discrete state space."""
    z = np.exp(1j * np.asarray(w, dtype=float) * dt)
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (z.size, n, 1)))
    return (C @ x)[:, 0, 0] + D[0, 0]


@dataclass(frozen=True)
class DiscreteCrossover:
    w_rad_s: float
    direction: str  # "falling" or "rising" |L| through 1 as w grows
    phase_margin_deg: float
    delay_margin_samples: float
    delay_margin_s: float


def discrete_margins(loop: SampledLoop, n_grid: int = 3000) -> dict:
    """Crossovers, PM, GM and delay margin (samples and s) of ``loop.open_loop()`` (module docstring)."""
    A, B, C, D, dt = loop.open_loop()
    wn = math.pi / dt
    w = np.concatenate([np.logspace(math.log10(wn) - 5, math.log10(wn), n_grid - 1)[:-1], [wn]])

    def L(x):
        return frequency_response(A, B, C, D, dt, np.atleast_1d(x))

    Lw = L(w)
    mag = np.abs(Lw) - 1.0
    cross = []
    for i in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
        wc = optimize.brentq(lambda x: abs(L(x)[0]) - 1.0, w[i], w[i + 1], xtol=1e-12 * w[i + 1])
        pm = float(np.remainder(np.degrees(np.angle(L(wc)[0])), 360.0) - 180.0)
        dm = math.radians(pm % 360.0) / (wc * dt)
        cross.append(DiscreteCrossover(float(wc), "falling" if mag[i] > 0 else "rising", pm, dm, dm * dt))
    # phase crossings: Im L = 0 with Re L < 0, plus the Nyquist end (z = -1, L real)
    gms = []
    im = Lw.imag
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        wp = optimize.brentq(lambda x: L(x)[0].imag, w[i], w[i + 1], xtol=1e-12 * w[i + 1])
        v = L(wp)[0]
        if v.real < 0:
            gms.append((1.0 / abs(v.real), float(wp)))
    L0 = L(0.0)[0]
    if L0.real < 0 and abs(L0.imag) <= 1e-12 * abs(L0):
        gms.append((1.0 / abs(L0.real), 0.0))
    if Lw[-1].real < 0:
        gms.append((1.0 / abs(Lw[-1].real), wn))
    pm_head = min(cross, key=lambda c: abs(c.phase_margin_deg)) if cross else None
    gm_head = min(gms, key=lambda g: abs(math.log(g[0]))) if gms else None
    falling = [c for c in cross if c.direction == "falling"]
    dm = min(falling, key=lambda c: c.delay_margin_samples) if falling else None
    return {
        "broken_at": "sensor output (held measured force)" if loop.mode == "tracking" else "robot impedance force",
        "dt_s": dt,
        "nyquist_rad_s": wn,
        "crossovers": [c.__dict__ for c in cross],
        "phase_margin_deg": pm_head.phase_margin_deg if pm_head else math.inf,
        "crossover_rad_s": pm_head.w_rad_s if pm_head else None,
        "gain_margin": gm_head[0] if gm_head else math.inf,
        "phase_crossover_rad_s": gm_head[1] if gm_head else None,
        "delay_margin_samples": dm.delay_margin_samples if dm else math.inf,
        "delay_margin_s": dm.delay_margin_s if dm else math.inf,
        "delay_margin_crossover_rad_s": dm.w_rad_s if dm else None,
    }


def closed_loop_with_delay(loop: SampledLoop, d: int) -> np.ndarray:
    """State matrix of the loop closed through d extra samples of delay at the break
    (x+ = A x + B y_(k-d) with y = -C x: 1 + L z^-d = 0)."""
    A, B, C, _, _ = loop.open_loop()
    n = A.shape[0]
    if d == 0:
        return A - B @ C
    N = n + d
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[:n, n + d - 1] = -B[:, 0]  # the oldest delayed output drives the input
    M[n, :n] = C[0]  # y_k enters the delay line
    for i in range(1, d):
        M[n + i, n + i - 1] = 1.0
    return M
