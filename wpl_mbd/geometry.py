"""The human's desired path (W_tar's curve) as geometry: y_d(s), its nearest point, samples."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
_GRID = np.arange(1001, dtype=float)


@dataclass(frozen=True)
class SinusoidPath:
    """y_d(s) = offset + amplitude sin(omega s + phase), s in [x_start, x_end], z = plane_z (m)."""

    amplitude_m: float
    omega_rad_per_m: float
    phase_rad: float
    offset_m: float
    x_start_m: float
    x_end_m: float
    plane_z_m: float = 0.0

    def y(self, s):
        return self.offset_m + self.amplitude_m * np.sin(self.omega_rad_per_m * s + self.phase_rad)

    def point(self, s: float) -> np.ndarray:
        return np.array([s, float(self.y(s)), self.plane_z_m])

    def points(self, count: int) -> np.ndarray:
        """``count`` points evenly spaced in x from x_start to x_end (e.g. W_tar)."""
        s = np.linspace(self.x_start_m, self.x_end_m, count)
        return np.column_stack([s, self.y(s), np.full(count, self.plane_z_m)])

    def same_x_point(self, pos: np.ndarray) -> np.ndarray:
        """The desired point at the robot's x (clamped to the path's x range)."""
        s = min(max(float(pos[0]), self.x_start_m), self.x_end_m)
        return np.array(
            [s, self.offset_m + self.amplitude_m * math.sin(self.omega_rad_per_m * s + self.phase_rad), self.plane_z_m]
        )

    def nearest_point(self, pos: np.ndarray) -> np.ndarray:
        """Nearest point of the curve, exactly as the spring_human FMU finds it (same operations):
        best of a 1001-point grid, then 80 golden-section steps on the grid cells around it."""
        x, y, z = float(pos[0]), float(pos[1]), float(pos[2])
        amp, om, ph, off = self.amplitude_m, self.omega_rad_per_m, self.phase_rad, self.offset_m
        x0, zp, span = self.x_start_m, self.plane_z_m, self.x_end_m - self.x_start_m
        dz2 = (zp - z) * (zp - z)

        def f(s: float) -> float:
            dx, dy = s - x, off + amp * math.sin(om * s + ph) - y
            return dx * dx + dy * dy + dz2

        grid = x0 + span * _GRID / 1000.0
        dx, dy = grid - x, off + amp * np.sin(om * grid + ph) - y
        j = int(np.argmin(dx * dx + dy * dy + dz2))
        a = x0 + span * float(max(j - 1, 0)) / 1000.0
        b = x0 + span * float(min(j + 1, 1000)) / 1000.0
        u, v = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        fu, fv = f(u), f(v)
        for _ in range(80):
            if fu < fv:
                b, v, fv = v, u, fu
                u = b - _GOLDEN * (b - a)
                fu = f(u)
            else:
                a, u, fu = u, v, fv
                v = a + _GOLDEN * (b - a)
                fv = f(v)
        s = (a + b) / 2.0
        return np.array([s, off + amp * math.sin(om * s + ph), zp])

    def distances(self, points: np.ndarray, candidates: int = 64, refinements: int = 30) -> np.ndarray:
        """Distance (m) of each point (n, 3) to the curve, vectorised.

        The nearest s lies within |s - x| <= d0, d0 the distance to the point at the same x (an
        upper bound), so ``candidates`` samples of that window and a golden-section refinement
        around the best of them find it (to ~1e-9 m for paths of this kind)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        dz2 = (z - self.plane_z_m) ** 2
        lo_s, hi_s = self.x_start_m, self.x_end_m

        def d2(s):
            return (s - x[:, None] if s.ndim == 2 else s - x) ** 2 + (
                self.y(s) - (y[:, None] if s.ndim == 2 else y)
            ) ** 2

        xc = np.clip(x, lo_s, hi_s)
        d0 = np.sqrt((xc - x) ** 2 + (self.y(xc) - y) ** 2)
        lo, hi = np.clip(x - d0, lo_s, hi_s), np.clip(x + d0, lo_s, hi_s)
        grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, candidates)[None, :]
        j = np.argmin(d2(grid), axis=1)
        step = (hi - lo) / (candidates - 1)
        a = np.maximum(grid[np.arange(len(x)), j] - step, lo)
        b = np.minimum(grid[np.arange(len(x)), j] + step, hi)
        c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        fc, fd = d2(c), d2(d)
        for _ in range(refinements):
            left = fc < fd
            b = np.where(left, d, b)
            a = np.where(left, a, c)
            c_new, d_new = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
            c, d = np.where(left, c_new, d), np.where(left, c, d_new)
            fc, fd = np.where(left, d2(c_new), fd), np.where(left, fc, d2(d_new))
        best = np.minimum(np.minimum(fc, fd), d2(0.5 * (a + b)))
        return np.sqrt(np.minimum(best, d0 * d0) + dz2)

    def dense(self, count: int = 20001) -> np.ndarray:
        """A dense polyline of the curve, for distance metrics."""
        return self.points(count)
