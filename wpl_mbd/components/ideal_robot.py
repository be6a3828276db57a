"""A robot that tracks its reference exactly: Eq. 3 with e = 0, so X = X_r."""

from __future__ import annotations

from collections.abc import Mapping

from .protocol import Component, ComponentDescription, Port

AXES = ("x", "y", "z")

DESCRIPTION = ComponentDescription(
    kind="ideal_robot",
    inputs=tuple(Port(f"ref_pos_{a}_m", "m", f"reference position {a}") for a in AXES)
    + tuple(Port(f"ref_vel_{a}_m_per_s", "m/s", f"reference velocity {a}", start=0.0) for a in AXES),
    outputs=tuple(Port(f"pos_{a}_m", "m", f"hand position {a}") for a in AXES)
    + tuple(Port(f"vel_{a}_m_per_s", "m/s", f"hand velocity {a}") for a in AXES),
    feedthrough=frozenset(
        (f"ref_{q}_{a}_{u}", f"{q}_{a}_{u}") for a in AXES for q, u in (("pos", "m"), ("vel", "m_per_s"))
    ),
    description="X = X_r, dX = dX_r (Eq. 3 with e = 0)",
)


class IdealRobot(Component):
    description = DESCRIPTION

    def __init__(self, name: str = "robot") -> None:
        super().__init__(name)
        self._out = {p.name: 0.0 for p in DESCRIPTION.outputs}

    def initialize(self, t0: float) -> None:
        pass

    def set_inputs(self, values: Mapping[str, float]) -> None:
        for key, value in values.items():
            self._out[key[4:]] = value  # "ref_pos_x_m" -> "pos_x_m"

    def get_outputs(self) -> dict[str, float]:
        return dict(self._out)

    def do_step(self, t: float, h: float) -> None:
        pass
