"""System files (``models/systems/*.toml``): which model fills each slot, and the connections.

The scenario they name (path, waypoints, learner) stays in its own file. Each component has a
``kind`` (``python``, ``fmu``, ``dart``; ``hil`` is reserved for hardware adapters), a ``model``
and ``parameters``; an FMU also takes ``start``: start values of the non-parameter variables FMI
2.0 lets a master set before initialisation (inputs, variables with initial "exact"/"approx").
A connection ``{ from = "a.out", to = "b.in" }`` may use ``{axis}`` in both
names to stand for x, y and z (or the axes it lists), and ``delayed = true`` to break an
algebraic loop with the value of the previous communication point, and ``conversion`` (one of
``round``, ``floor``, ``ceil``, ``truncate``, ``nonzero``) to connect a Real output to an
Integer or Boolean input (or Integer to Boolean), which is refused without one.

Component names and the ports a connection names follow one rule (``config.values.IDENTIFIER``:
a letter or ``_``, then letters, digits, ``_`` or ``-``, at most 64 characters): they name the
record's columns (``component.port``).

Values are typed as written (``config.loading``). Relative paths resolve against the system
file, always: ``system.scenario``, an FMU ``model`` and every parameter named ``*_path``
(e.g. the DART Sawyer's ``urdf_path``).

Multi-rate: a component may set its own communication step ``step_s``, an integer multiple of
``system.step_s`` (the base step); the master then exchanges with it every that many base steps
and holds its inputs and outputs in between (``wpl_mbd.cosim.master``). Without it the
component communicates at the base step.
"""

from __future__ import annotations

import string
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, ConfigDict, Field, field_validator, model_validator

from ..errors import ConfigError
from .files import WHAT, peek_kind, read_kind
from .loading import Array, Str, Strict, validate
from .values import IDENTIFIER, check_identifier, check_name, check_value_type


def _scalar(value: Any) -> Any:
    try:
        return check_value_type("", "", value)
    except ConfigError as exc:
        raise ValueError(exc.allowed) from None


#: A component parameter as written: a finite number, a boolean or a string (checked against the
#: component's declared type when the component is built).
ParamValue = Annotated[Any, AfterValidator(_scalar)]
KINDS = ("python", "fmu", "dart", "hil")


class SystemMeta(Strict):
    """With a controller: the scenario and method it runs. Without (e.g. FMU-only): a stop time."""

    name: str = Field(min_length=1)
    description: str
    step_s: float = Field(gt=0)
    scenario: str | None = None  # path of the scenario file, relative to the system file
    method: Literal["proposed", "adam", "ilc", "none"] | None = None
    iterations: int | None = Field(default=None, ge=1, le=1000)
    stop_time_s: float | None = Field(default=None, gt=0)
    record_every_steps: int = Field(default=1, ge=1)

    @field_validator("name")
    @classmethod
    def _plain_name(cls, value: str) -> str:
        return check_name(value)


class ComponentCfg(Strict):
    kind: Literal["python", "fmu", "dart", "hil"]
    model: str = Field(min_length=1)
    parameters: dict[str, ParamValue] = Field(default_factory=dict)
    start: dict[str, ParamValue] = Field(default_factory=dict)  # FMU only: start values of non-parameters
    step_s: float | None = Field(default=None, gt=0, allow_inf_nan=False)  # own step: a multiple of system.step_s
    isolate: bool = Field(default=False, strict=True)  # fmu: run it in a child process of its own
    step_timeout_s: float | None = Field(default=None, gt=0, allow_inf_nan=False)  # isolated fmu: longest FMI call

    @model_validator(mode="after")
    def _isolation(self):
        if self.isolate and self.kind != "fmu":
            raise ValueError(f"isolate = true is for kind = 'fmu' components, not kind = '{self.kind}'")
        if self.step_timeout_s is not None and not self.isolate:
            raise ValueError("step_timeout_s needs isolate = true (only a child process can be stopped mid-call)")
        return self

    @field_validator("start")
    @classmethod
    def _start_for_fmus(cls, value: dict, info) -> dict:
        if value and info.data.get("kind") != "fmu":
            raise ValueError("start values are for FMU components (kind = 'fmu'); use parameters")
        return value


class ConnectionCfg(Strict):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, strict=True)

    src: str = Field(alias="from")
    dst: str = Field(alias="to")
    delayed: bool = False
    conversion: Literal["round", "floor", "ceil", "truncate", "nonzero"] | None = None
    axes: Annotated[tuple[Str, ...], Array] = Field(default=("x", "y", "z"), min_length=1)

    @field_validator("src", "dst")
    @classmethod
    def _dotted(cls, value: str) -> str:
        try:
            fields = [f for _, f, spec, conv in string.Formatter().parse(value) if f is not None or spec or conv]
        except ValueError as exc:  # a stray { or }
            raise ValueError(
                f"'{value}': {exc}; the only placeholder is {{axis}} (write {{{{ }}}} for a brace)"
            ) from None
        bad = [f for f in fields if f != "axis"]
        if bad:
            raise ValueError(f"'{value}': unknown placeholder {{{bad[0]}}}; the only placeholder is {{axis}}")
        comp, dot, port = value.partition(".")
        if not (comp and dot and port):
            raise ValueError(f"'{value}' must be 'component.port'")
        check_identifier("component", comp.replace("{axis}", "x"), comp)
        check_identifier("port", port.replace("{axis}", "x"), port)
        return value

    @field_validator("axes")
    @classmethod
    def _distinct(cls, value: tuple) -> tuple:
        if len(set(value)) != len(value) or not all(IDENTIFIER.fullmatch(a) for a in value):
            raise ValueError(f"axes {list(value)} must be distinct non-empty names (e.g. ['x', 'y'])")
        return value

    def expanded(self) -> list[tuple[str, str]]:
        if "{axis}" in self.src or "{axis}" in self.dst:
            return [(self.src.format(axis=a), self.dst.format(axis=a)) for a in self.axes]
        return [(self.src, self.dst)]


class SystemFile(Strict):
    system: SystemMeta
    components: dict[str, ComponentCfg]
    connections: list[ConnectionCfg]
    # overrides for ``wpl-mbd analyze`` (checked by wpl_mbd.analysis.from_system_file)
    analysis: dict[str, ParamValue | list[float]] = Field(default_factory=dict)

    @field_validator("components", mode="before")
    @classmethod
    def _names(cls, value):
        for name in value if isinstance(value, dict) else ():
            check_identifier("component name", name)
        return value

    @field_validator("components")
    @classmethod
    def _one_controller(cls, value: dict) -> dict:
        controllers = [n for n, c in value.items() if c.kind == "python" and c.model == "controller"]
        if controllers and controllers != ["controller"]:
            raise ValueError(
                "a system has at most one component with kind = 'python', model = 'controller', "
                f"named 'controller'; found {controllers}"
            )
        return value

    @property
    def has_controller(self) -> bool:
        return "controller" in self.components

    @property
    def fmu_only(self) -> bool:
        return all(c.kind == "fmu" for c in self.components.values())

    def component_step_s(self, name: str) -> float:
        """The communication step of component ``name`` (s): its own ``step_s``, else the system's."""
        own = self.components[name].step_s
        return self.system.step_s if own is None else own

    def multiples(self) -> dict[str, int]:
        """Component name -> its communication step in base steps (``Master(multiples=...)``)."""
        return {name: step_multiple(self.component_step_s(name), self.system.step_s) or 1 for name in self.components}

    @property
    def multi_rate(self) -> bool:
        return any(m != 1 for m in self.multiples().values())


#: Relative tolerance of "an integer multiple of the base step" (floating-point spelling of the steps).
MULTIPLE_TOLERANCE = 1e-9


def step_multiple(step_s: float, base_s: float) -> int | None:
    """``step_s / base_s`` when it is an integer >= 1 (to ``MULTIPLE_TOLERANCE``), else None."""
    m = round(step_s / base_s)
    if m < 1 or abs(m * base_s - step_s) > MULTIPLE_TOLERANCE * step_s:
        return None
    return m


def is_system_file(path: str | Path) -> bool:
    """True for a readable TOML file with a [system] table (a scenario file has [scenario])."""
    return peek_kind(path) == "system"


def _resolved_paths(spec: SystemFile, base: Path) -> SystemFile:
    """``spec`` with every relative ``*_path`` parameter made absolute against ``base`` (the system file's folder)."""
    components = {}
    for name, cfg in spec.components.items():
        params = {
            k: str((base / v).resolve())
            if k.endswith("_path") and isinstance(v, str) and v and not Path(v).is_absolute()
            else v
            for k, v in cfg.parameters.items()
        }
        components[name] = cfg.model_copy(update={"parameters": params}) if params != cfg.parameters else cfg
    return spec.model_copy(update={"components": components})


def load_system_file(path: str | Path) -> tuple[SystemFile, Path | None]:
    """The validated system file and the resolved path of its scenario (None without one)."""
    path = Path(path)
    spec = validate(SystemFile, read_kind(path, "system"), str(path))
    spec = _resolved_paths(spec, path.parent)
    meta = spec.system
    if spec.has_controller:
        for key in ("scenario", "method"):
            if getattr(meta, key) is None:
                raise ConfigError(str(path), f"system.{key}", None, "required: the system has a controller")
    elif meta.stop_time_s is None:
        raise ConfigError(
            str(path), "system.stop_time_s", None, "required: the system has no controller to end the run"
        )
    for name, cfg in spec.components.items():
        if cfg.step_s is not None and step_multiple(cfg.step_s, meta.step_s) is None:
            base = meta.step_s
            raise ConfigError(
                str(path),
                f"components.{name}.step_s",
                cfg.step_s,
                f"an integer multiple of system.step_s = {base:g} s ({base:g}, {2 * base:g}, {3 * base:g}, ... s)",
            )
    if meta.scenario is None:
        return spec, None
    scenario = (path.parent / meta.scenario).resolve()
    if scenario.is_dir():
        raise ConfigError(
            str(path), "system.scenario", meta.scenario, f"{scenario} is a directory; expected {WHAT['scenario']}"
        )
    if not scenario.is_file():
        raise ConfigError(str(path), "system.scenario", meta.scenario, f"no such scenario file ({scenario})")
    if peek_kind(scenario) == "system":
        raise ConfigError(
            str(path),
            "system.scenario",
            meta.scenario,
            f"{scenario} is a system file (it has a [system] table); expected {WHAT['scenario']}",
        )
    return spec, scenario
