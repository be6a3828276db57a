"""Additive Gaussian force noise, seeded: an idealised sensor (no delay, no hold) for analysis checks."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .protocol import Component, ComponentDescription, Port

AXES = ("x", "y", "z")

DESCRIPTION = ComponentDescription(
    kind="force_noise",
    inputs=tuple(Port(f"force_{a}_N", "N", f"true force {a}") for a in AXES),
    outputs=tuple(Port(f"measured_force_{a}_N", "N", f"true force {a} + N(0, sigma^2)") for a in AXES),
    parameters=(Port("sigma_N", "N", "noise standard deviation per axis"), Port("seed", "1", "random seed")),
    feedthrough=frozenset((f"force_{a}_N", f"measured_force_{a}_N") for a in AXES),
    description="F_measured = F + n, n ~ N(0, sigma^2 I), a new draw at every communication point",
)


class ForceNoise(Component):
    description = DESCRIPTION

    def __init__(self, sigma_N: float, seed: int, name: str = "sensor") -> None:
        super().__init__(name)
        self.sigma, self.seed = float(sigma_N), int(seed)
        self._force = [0.0, 0.0, 0.0]

    def initialize(self, t0: float) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._noise = self.sigma * self._rng.standard_normal(3)

    def set_inputs(self, values: Mapping[str, float]) -> None:
        for i, a in enumerate(AXES):
            self._force[i] = values.get(f"force_{a}_N", self._force[i])

    def get_outputs(self) -> dict[str, float]:
        n = self._noise
        return {f"measured_force_{a}_N": self._force[i] + float(n[i]) for i, a in enumerate(AXES)}

    def do_step(self, t: float, h: float) -> None:
        self._noise = self.sigma * self._rng.standard_normal(3)
