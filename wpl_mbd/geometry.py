"""The human's desired path (W_tar's curve) as geometry: y_d(s), its nearest point, samples."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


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
        return self.point(s)

    def nearest_point(self, pos: np.ndarray) -> np.ndarray:
        """Nearest point of the curve: best of a 1001-point grid, then 80 golden-section steps."""
        x0, x1 = self.x_start_m, self.x_end_m
        grid = np.linspace(x0, x1, 1001)
        d2 = (grid - pos[0]) ** 2 + (self.y(grid) - pos[1]) ** 2
        j = int(np.argmin(d2))
        a, b = grid[max(j - 1, 0)], grid[min(j + 1, 1000)]

        def f(s: float) -> float:
            return (s - pos[0]) ** 2 + (float(self.y(s)) - pos[1]) ** 2

        c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        fc, fd = f(c), f(d)
        for _ in range(80):
            if fc < fd:
                b, d, fd = d, c, fc
                c = b - _GOLDEN * (b - a)
                fc = f(c)
            else:
                a, c, fc = c, d, fd
                d = a + _GOLDEN * (b - a)
                fd = f(d)
        return self.point(0.5 * (a + b))

    def dense(self, count: int = 20001) -> np.ndarray:
        """A dense polyline of the curve, for distance metrics."""
        return self.points(count)
