"""The paper's spring human: F_h = K_h (X_h - X) (Eq. 4), in Python."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from ..errors import ConfigError
from ..geometry import SinusoidPath
from .protocol import Component, ComponentDescription, Port

AXES = ("x", "y", "z")
TARGETS = ("same_x", "nearest")
_POS = tuple(f"pos_{a}_m" for a in AXES)

DESCRIPTION = ComponentDescription(
    kind="spring_human",
    inputs=tuple(Port(f"pos_{a}_m", "m", f"robot hand position {a}") for a in AXES),
    outputs=tuple(Port(f"force_{a}_N", "N", f"force the human applies, {a}") for a in AXES),
    parameters=(Port("stiffness_N_per_m", "N/m", "K_h"),),
    feedthrough=frozenset((f"pos_{a}_m", f"force_{b}_N") for a in AXES for b in AXES),
    description="F_h = K_h (X_h - X), X_h on the desired path (Eq. 4)",
)


class SpringHuman(Component):
    description = DESCRIPTION

    def __init__(self, path: SinusoidPath, stiffness_N_per_m: float, target: str = "same_x",
                 name: str = "human") -> None:
        super().__init__(name)
        if target not in TARGETS:
            raise ConfigError("<spring human>", "human.target", target, f"must be one of {TARGETS}")
        self.path, self.k = path, float(stiffness_N_per_m)
        self._same_x = target == "same_x"
        self._target = path.same_x_point if self._same_x else path.nearest_point
        self._pos = [0.0, 0.0, 0.0]

    def force(self, pos: np.ndarray) -> np.ndarray:
        """Eq. 4 at hand position ``pos``."""
        pos = np.asarray(pos, dtype=float)
        return self.k * (self._target(pos) - pos)

    def initialize(self, t0: float) -> None:
        pass

    def set_inputs(self, values: Mapping[str, float]) -> None:
        for i, key in enumerate(_POS):
            if key in values:
                self._pos[i] = values[key]

    def get_outputs(self) -> dict[str, float]:
        if self._same_x:  # Eq. 4 in floats: the hot path of the plain-Python simulation
            p, (x, y, z) = self.path, self._pos
            s = min(max(x, p.x_start_m), p.x_end_m)
            yd = p.offset_m + p.amplitude_m * math.sin(p.omega_rad_per_m * s + p.phase_rad)
            k = self.k
            return {"force_x_N": k * (s - x), "force_y_N": k * (yd - y), "force_z_N": k * (p.plane_z_m - z)}
        f = self.force(self._pos)
        return {"force_x_N": float(f[0]), "force_y_N": float(f[1]), "force_z_N": float(f[2])}

    def do_step(self, t: float, h: float) -> None:
        pass
