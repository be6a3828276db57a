"""The paper's spring human: F_h = K_h (X_h - X) (Eq. 4), in Python.

The Python twin of the ``spring_human`` FMU: the same parameter names, encodings, defaults and
ranges (``fmus/spring_human/model.toml``), so a system file can swap ``kind = "python"`` and
``kind = "fmu"`` without touching its parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..errors import ConfigError
from ..geometry import SinusoidPath
from .protocol import Component, ComponentDescription, Port

AXES = ("x", "y", "z")
TARGETS = ("same_x", "nearest")  # target_mode 0, 1
_POS = tuple(f"pos_{a}_m" for a in AXES)

#: the desired path y_d(s) = offset + amplitude sin(omega s + phase), s in [x_start, x_end], z = plane_z;
#: defaults: the paper's simulation (bound from the scenario in a system file)
PATH_PARAMETERS = (
    Port("path_amplitude_m", "m", "amplitude of the desired path", 0.2),
    Port("path_omega_rad_per_m", "rad/m", "spatial angular frequency omega of the desired path", 10 * math.pi / 3),
    Port("path_phase_rad", "rad", "phase of the desired path", 4 * math.pi / 3),
    Port("path_offset_m", "m", "offset of the desired path", 0.44),
    Port("path_x_start_m", "m", "start x of the desired path (P_0)", -0.7),
    Port("path_x_end_m", "m", "end x of the desired path (P_N)", -0.1),
    Port("plane_z_m", "m", "z of the plane of the desired path", 0.0),
)

DESCRIPTION = ComponentDescription(
    kind="spring_human",
    inputs=tuple(Port(f"pos_{a}_m", "m", f"robot hand position {a}") for a in AXES),
    outputs=tuple(Port(f"force_{a}_N", "N", f"force the human applies, {a}") for a in AXES),
    parameters=(
        Port("stiffness_N_per_m", "N/m", "K_h, equivalent stiffness of the human arm (Eq. 4)", 10.0, min=0.0),
        Port(
            "target_mode",
            "",
            "0 = same_x: X_h at the robot's x (clamped); 1 = nearest point of the path",
            0,
            min=0,
            max=1,
            type="Integer",
        ),
    )
    + PATH_PARAMETERS,
    feedthrough=frozenset((f"pos_{a}_m", f"force_{b}_N") for a in AXES for b in AXES),
    description="F_h = K_h (X_h - X), X_h on the desired path (Eq. 4)",
)


def _mode(value: object, where: str) -> int:
    """0 or 1 from ``value`` (0, 1, 0.0, 1.0); anything else is a ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value not in (0, 1):
        raise ConfigError(where, "target_mode", value, "must be 0 (same_x) or 1 (nearest)")
    return int(value)


class SpringHuman(Component):
    """``SpringHuman(name, **parameters)``, the constructor contract of a registered model: the
    parameters of ``description`` by name (missing ones take their declared default)."""

    description = DESCRIPTION
    #: old spelling -> what to write instead (said by the system builder)
    renamed_parameters = {
        "target": 'target_mode (0 = same_x, 1 = nearest), as in the spring_human FMU; was "same_x"/"nearest"'
    }

    def __init__(self, name: str = "human", **parameters) -> None:
        super().__init__(name)
        where = f"component '{name}'"
        declared = {port.name: port.start for port in DESCRIPTION.parameters}
        for key, value in parameters.items():
            if key not in declared:
                allowed = self.renamed_parameters.get(key, f"unknown parameter; parameters: {list(declared)}")
                raise ConfigError(
                    where, key, value, ("renamed to " + allowed) if key in self.renamed_parameters else allowed
                )
        p = {**declared, **parameters}
        mode = _mode(p["target_mode"], where)
        if not p["stiffness_N_per_m"] >= 0:
            raise ConfigError(where, "stiffness_N_per_m", p["stiffness_N_per_m"], "must be >= 0 N/m")
        self.path = SinusoidPath(*(float(p[port.name]) for port in PATH_PARAMETERS))
        self.k = float(p["stiffness_N_per_m"])
        self._same_x = mode == 0
        self._pos = [0.0, 0.0, 0.0]

    @classmethod
    def on_path(
        cls, path: SinusoidPath, stiffness_N_per_m: float, target: str = "same_x", name: str = "human"
    ) -> SpringHuman:
        """The spring human of a scenario: its path, K_h and ``target`` ("same_x" or "nearest")."""
        if target not in TARGETS:
            raise ConfigError("<spring human>", "human.target", target, f"must be one of {TARGETS}")
        values = (
            path.amplitude_m,
            path.omega_rad_per_m,
            path.phase_rad,
            path.offset_m,
            path.x_start_m,
            path.x_end_m,
            path.plane_z_m,
        )
        return cls(
            name,
            stiffness_N_per_m=stiffness_N_per_m,
            target_mode=TARGETS.index(target),
            **{port.name: v for port, v in zip(PATH_PARAMETERS, values)},
        )

    def target(self) -> tuple[float, float, float]:
        """X_h, the desired-path point for the current hand position (target_mode)."""
        if self._same_x:  # in floats: the hot path of the plain-Python simulation
            p, x = self.path, self._pos[0]
            s = min(max(x, p.x_start_m), p.x_end_m)
            return s, p.offset_m + p.amplitude_m * math.sin(p.omega_rad_per_m * s + p.phase_rad), p.plane_z_m
        xh, yh, zh = self.path.nearest_point(np.asarray(self._pos, dtype=float))
        return float(xh), float(yh), float(zh)

    def initialize(self, t0: float) -> None:
        pass

    def set_inputs(self, values: Mapping[str, float]) -> None:
        for i, key in enumerate(_POS):
            if key in values:
                self._pos[i] = values[key]

    def get_outputs(self) -> dict[str, float]:
        (xh, yh, zh), (x, y, z), k = self.target(), self._pos, self.k
        return {"force_x_N": k * (xh - x), "force_y_N": k * (yh - y), "force_z_N": k * (zh - z)}  # Eq. 4

    def do_step(self, t: float, h: float) -> None:
        pass
