"""The models a system file's slot can hold, keyed by (kind, model): a description and a factory.

Every slot filler goes through one path (:func:`build_component`): look the entry up, check the
file's parameters against the entry's description (names; numbers within ``Port.min``/``max``),
add the scenario bindings for declared parameters the file leaves out, then the declared
defaults (``Port.start``), and call the factory with all of them. The builder has no branch per
model or kind.

- Built-in entries are listed once, in :data:`BUILTIN` (module and class, imported when used).
- ``kind = "fmu"`` is resolved per file: an FMU of ``fmus/`` by name or a ``.fmu`` path; its
  description (and the min/max of its parameters) comes from its modelDescription.xml.
- Other packages add entries with :func:`register` (a class following the constructor contract)
  or :func:`register_factory`; a kind whose entries live in a package that registers them on
  import is named in :data:`PROVIDERS` (``hil``: ``wpl_mbd.hil``).

Constructor contract of a registered class: ``Model(name, **parameters)`` where ``parameters``
holds every parameter of ``Model.description.parameters`` (checked, bound, defaulted), and
nothing else; the class attribute ``description`` is a :class:`ComponentDescription`.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from ..components.protocol import Component, ComponentDescription, Port
from ..config.loading import did_you_mean
from ..config.values import check_parameters as check_value_types
from ..errors import ConfigError

if TYPE_CHECKING:
    from ..config.scenario import Scenario

__all__ = [
    "BUILTIN",
    "PROVIDERS",
    "BuildContext",
    "ModelEntry",
    "build_component",
    "check_parameters",
    "describe",
    "lookup",
    "models",
    "register",
    "register_factory",
]


@dataclass(frozen=True)
class BuildContext:
    """What a factory may use besides its parameters: the system file and its scenario."""

    file: str  # the system file (for errors)
    base: Path  # its folder: relative paths in it are relative to this
    scenario: Scenario | None = None  # when the system file names one
    method: str | None = None
    iterations: int | None = None
    step_s: float | None = None


#: factory(name, parameters, context) -> Component
Factory = Callable[[str, dict, BuildContext], Component]
_C = TypeVar("_C", bound=Component)


@dataclass(frozen=True)
class ModelEntry:
    """One model a slot can hold."""

    kind: str
    model: str
    description: ComponentDescription
    factory: Factory
    needs_scenario: bool = False  # the factory reads context.scenario (the controller)
    parameters_note: str = ""  # said when an unknown parameter is given, e.g. where they come from
    renamed: Mapping[str, str] = dataclasses.field(default_factory=dict)  # old name -> what to write instead


#: (kind, model) -> "module:Class" of the built-in classes following the constructor contract.
BUILTIN: dict[tuple[str, str], str] = {
    ("python", "ideal_robot"): "wpl_mbd.components.ideal_robot:IdealRobot",
    ("python", "spring_human"): "wpl_mbd.components.spring_human:SpringHuman",
    ("dart", "sawyer"): "wpl_mbd.components.dart_sawyer:DartSawyer",
    # new-model adds Python models above this line
}
#: kind -> module that registers that kind's models when imported.
PROVIDERS: dict[str, str] = {"hil": "wpl_mbd.hil"}

_entries: dict[tuple[str, str], ModelEntry] = {}


def _controller_entry() -> ModelEntry:
    from ..components.controller import _description
    from .from_scenario import make_controller

    def factory(name: str, params: dict, ctx: BuildContext) -> Component:
        # needs_scenario: build_component checked the scenario; a system file with a controller names
        # its method, and the builder gives each component its step
        assert ctx.scenario is not None and ctx.method is not None and ctx.step_s is not None
        return make_controller(ctx.scenario, ctx.method, ctx.step_s, name=name)

    return ModelEntry(
        "python",
        "controller",
        _description("reference"),
        factory,
        needs_scenario=True,
        parameters_note="the controller takes its parameters from the scenario file",
    )


_SPECIAL: dict[tuple[str, str], Callable[[], ModelEntry]] = {("python", "controller"): _controller_entry}


def register(kind: str, model: str, cls: type[_C], needs_scenario: bool = False) -> type[_C]:
    """Register a class following the constructor contract; returns it (usable as a decorator helper)."""

    def factory(name: str, params: dict, ctx: BuildContext) -> Component:
        return cls(name, **params)

    register_factory(
        kind, model, cls.description, factory, needs_scenario, renamed=getattr(cls, "renamed_parameters", {})
    )
    return cls


def register_factory(
    kind: str,
    model: str,
    description: ComponentDescription,
    factory: Factory,
    needs_scenario: bool = False,
    parameters_note: str = "",
    renamed: Mapping[str, str] | None = None,
) -> None:
    """Register ``factory(name, parameters, context)`` for (kind, model); a second registration replaces the first."""
    _entries[(kind, model)] = ModelEntry(
        kind, model, description, factory, needs_scenario, parameters_note, dict(renamed or {})
    )


def _load_provider(kind: str) -> None:
    module = PROVIDERS.get(kind)
    if module is None:
        return
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name is not None and module.startswith(e.name):
            return  # the package is not in this version
        raise


def models(kind: str) -> tuple[str, ...]:
    """The registered model names of ``kind`` (for ``fmu``: the FMUs of fmus/), sorted."""
    if kind == "fmu":
        from ..fmu_build import model_names

        return model_names()
    _load_provider(kind)
    names = {m for k, m in (*BUILTIN, *_SPECIAL, *_entries) if k == kind}
    return tuple(sorted(names))


def lookup(kind: str, model: str, file: str = "<system>", key: str = "model", base: Path | None = None) -> ModelEntry:
    """The entry for (kind, model); raises ConfigError naming ``file``, ``key`` and the known models."""
    if kind == "fmu":
        return _fmu_entry(model, file, key, Path(base) if base is not None else Path.cwd())
    if (kind, model) in _entries:
        return _entries[(kind, model)]
    if (kind, model) in _SPECIAL:
        _entries[(kind, model)] = _SPECIAL[(kind, model)]()
        return _entries[(kind, model)]
    if (kind, model) in BUILTIN:
        module, _, cls = BUILTIN[(kind, model)].partition(":")
        register(kind, model, getattr(importlib.import_module(module), cls))
        return _entries[(kind, model)]
    known = models(kind)
    if (kind, model) in _entries:  # registered by its provider just now
        return _entries[(kind, model)]
    if not known:
        raise ConfigError(
            file,
            key,
            model,
            f"no {kind} models are available in this version"
            + (f" (they come with {PROVIDERS[kind]})" if kind in PROVIDERS else ""),
        )
    raise ConfigError(file, key, model, f"{kind} models are {known}")


def _fmu_entry(model: str, file: str, key: str, base: Path) -> ModelEntry:
    from ..components.fmu import FmuComponent
    from ..components.fmu_check import load_fmu_of
    from ..fmu_build import ensure_fmu, model_names

    if model in model_names():
        path = ensure_fmu(model)
    else:
        path = (base / model).resolve()
        if not path.is_file():
            raise ConfigError(
                file, key, model, f"an FMU of ours ({', '.join(model_names())}) or the path of a .fmu file"
            )
    info = load_fmu_of(file, key, model, path)  # a bad FMU file: one line naming the system file and key
    types = {v.name: v.type for v in info.variables.values()}  # FMI types: a Boolean takes true/false, a Real a number
    ranges = {v.name: (v.min, v.max) for v in info.model_description.modelVariables if v.causality == "parameter"}

    def ranged(port: Port) -> Port:
        lo, hi = ranges.get(port.name, (None, None))
        return dataclasses.replace(port, min=None if lo is None else float(lo), max=None if hi is None else float(hi))

    desc = dataclasses.replace(
        info.description, parameters=tuple(ranged(p) for p in info.description.parameters), _index={}
    )

    def factory(name: str, params: dict, ctx: BuildContext) -> Component:
        comp = FmuComponent(name, path)
        check_value_types(ctx.file, f"components.{name}.parameters", params, desc.parameters, types)
        comp.set_parameters(params)
        return comp

    return ModelEntry("fmu", info.model_identifier, desc, factory)


def describe(kind: str, model: str, file: str = "<system>", base: Path | None = None) -> ComponentDescription:
    """The description of (kind, model) without building it: what a study may override."""
    return lookup(kind, model, file, base=base).description


def check_parameters(
    given: Mapping[str, object],
    description: ComponentDescription,
    file: str,
    where: str,
    what: str,
    note: str = "",
    renamed: Mapping[str, str] | None = None,
) -> None:
    """Names declared; values of parameters with a declared range: numbers within it."""
    ports = {p.name: p for p in description.parameters}
    for key, value in given.items():
        port = ports.get(key)
        if port is None and renamed and key in renamed:
            raise ConfigError(file, f"{where}.{key}", value, f"renamed to {renamed[key]}")
        if port is None:
            raise ConfigError(
                file,
                f"{where}.{key}",
                value,
                (note or f"not a parameter of {what}; parameters: {list(ports)}") + did_you_mean(key, ports),
            )
        if port.min is None and port.max is None:
            continue
        lo = -math.inf if port.min is None else port.min
        hi = math.inf if port.max is None else port.max
        integer = port.type in ("Integer", "Enumeration")
        if (
            not isinstance(value, (int, float))
            or isinstance(value, bool)
            or not math.isfinite(value)
            or not lo <= value <= hi
            or (integer and value != int(value))
        ):
            unit = f" {port.unit}" if port.unit not in ("", "1") else ""
            kind = "an integer" if integer else "a number"
            raise ConfigError(
                file,
                f"{where}.{key}",
                value,
                f"must be {kind} in [{lo:g}, {hi:g}]{unit} (the declared range of {what})",
            )


def build_component(
    name: str, kind: str, model: str, given: Mapping[str, object], bindings: Mapping[str, float], ctx: BuildContext
) -> Component:
    """Check, bind, default and build the component ``name`` of a system file (the one path for every slot)."""
    where = f"components.{name}"
    entry = lookup(kind, model, ctx.file, f"{where}.model", ctx.base)
    what = f"FMU '{entry.model}'" if kind == "fmu" else f"{kind} model '{model}'"
    if entry.needs_scenario and ctx.scenario is None:
        raise ConfigError(
            ctx.file, "system.scenario", None, f"required: {what} ('{name}') takes its values from the scenario"
        )
    check_parameters(
        given, entry.description, ctx.file, f"{where}.parameters", what, entry.parameters_note, entry.renamed
    )
    check_value_types(ctx.file, f"{where}.parameters", given, entry.description.parameters)  # typed as written
    declared = [p for p in entry.description.parameters]
    # FMUs keep their own starts
    params: dict[str, object] = {p.name: p.start for p in declared if p.start is not None and kind != "fmu"}
    params.update({p.name: bindings[p.name] for p in declared if p.name in bindings})
    params.update(given)
    try:
        return entry.factory(name, params, ctx)
    except ConfigError as exc:  # a model's own parameter check: name the file and the key path
        if exc.file == ctx.file:
            raise
        raise ConfigError(ctx.file, f"{where}.parameters.{exc.key}", exc.value, exc.allowed) from None
