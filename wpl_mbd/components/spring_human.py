"""The paper's spring human: F_h = K_h (X_h - X) (Eq. 4), in Python."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..errors import ConfigError
from ..geometry import SinusoidPath
from .protocol import Component, ComponentDescription, Port

AXES = ("x", "y", "z")
TARGETS = ("same_x", "nearest")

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
        self._target = path.same_x_point if target == "same_x" else path.nearest_point
        self._pos = np.zeros(3)

    def force(self, pos: np.ndarray) -> np.ndarray:
        """Eq. 4 at hand position ``pos``."""
        return self.k * (self._target(pos) - pos)

    def initialize(self, t0: float) -> None:
        pass

    def set_inputs(self, values: Mapping[str, float]) -> None:
        for i, a in enumerate(AXES):
            key = f"pos_{a}_m"
            if key in values:
                self._pos[i] = values[key]

    def get_outputs(self) -> dict[str, float]:
        f = self.force(self._pos)
        return {"force_x_N": float(f[0]), "force_y_N": float(f[1]), "force_z_N": float(f[2])}

    def do_step(self, t: float, h: float) -> None:
        pass
