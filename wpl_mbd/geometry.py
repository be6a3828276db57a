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
        return np.array([s, self.offset_m + self.amplitude_m * math.sin(self.omega_rad_per_m * s + self.phase_rad),
                         self.plane_z_m])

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

    def dense(self, count: int = 20001) -> np.ndarray:
        """A dense polyline of the curve, for distance metrics."""
        return self.points(count)
