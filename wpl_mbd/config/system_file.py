"""System files (``models/systems/*.toml``): which model fills each slot, and the connections.

The scenario they name (path, waypoints, learner) stays in its own file. Each component has a
``kind`` (``python``, ``fmu``, ``dart``; ``hil`` is reserved for hardware adapters), a ``model``
and ``parameters``. A connection ``{ from = "a.out", to = "b.in" }`` may use ``{axis}`` in both
names to stand for x, y and z (or the axes it lists), and ``delayed = true`` to break an
algebraic loop with the value of the previous communication point.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Union

from pydantic import ConfigDict, Field, field_validator

from ..errors import ConfigError
from ..learning import METHOD_NAMES
from .loading import Strict, read_toml, validate

ParamValue = Union[bool, int, float, str]
KINDS = ("python", "fmu", "dart", "hil")


class SystemMeta(Strict):
    name: str = Field(min_length=1)
    description: str
    scenario: str  # path of the scenario file, relative to the system file
    method: Literal["proposed", "adam", "ilc", "none"]
    step_s: float = Field(gt=0)
    iterations: int | None = Field(default=None, ge=1, le=1000)
    record_every_steps: int = Field(default=1, ge=1)


class ComponentCfg(Strict):
    kind: Literal["python", "fmu", "dart", "hil"]
    model: str = Field(min_length=1)
    parameters: dict[str, ParamValue] = Field(default_factory=dict)


class ConnectionCfg(Strict):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    src: str = Field(alias="from")
    dst: str = Field(alias="to")
    delayed: bool = False
    axes: tuple[str, ...] = ("x", "y", "z")

    @field_validator("src", "dst")
    @classmethod
    def _dotted(cls, value: str) -> str:
        comp, dot, port = value.partition(".")
        if not (comp and dot and port):
            raise ValueError(f"'{value}' must be 'component.port'")
        return value

    def expanded(self) -> list[tuple[str, str]]:
        if "{axis}" in self.src or "{axis}" in self.dst:
            return [(self.src.format(axis=a), self.dst.format(axis=a)) for a in self.axes]
        return [(self.src, self.dst)]


class SystemFile(Strict):
    system: SystemMeta
    components: dict[str, ComponentCfg]
    connections: list[ConnectionCfg]

    @field_validator("components")
    @classmethod
    def _has_controller(cls, value: dict) -> dict:
        controllers = [n for n, c in value.items() if c.kind == "python" and c.model == "controller"]
        if controllers != ["controller"]:
            raise ValueError("needs exactly one component with kind = 'python', model = 'controller', named "
                             f"'controller'; found {controllers}")
        return value


def is_system_file(path: str | Path) -> bool:
    """True for a TOML file with a [system] table (a scenario file has [scenario])."""
    p = Path(path)
    return p.suffix == ".toml" and p.is_file() and "system" in read_toml(p)


def load_system_file(path: str | Path) -> tuple[SystemFile, Path]:
    """The validated system file and the resolved path of its scenario."""
    path = Path(path)
    spec = validate(SystemFile, read_toml(path), str(path))
    scenario = (path.parent / spec.system.scenario).resolve()
    if not scenario.is_file():
        raise ConfigError(str(path), "system.scenario", spec.system.scenario, f"no such scenario file ({scenario})")
    return spec, scenario
