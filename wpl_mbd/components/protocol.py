"""The component protocol: FMI 2.0 co-simulation semantics for every slot filler.

A component has an immutable :class:`ComponentDescription` (ports with units, parameters,
direct feedthrough per input/output pair) and a running instance that holds the state.
The master drives every instance through the FMI 2.0 co-simulation sequence::

    enter_initialization(t0)             # setupExperiment, start values, enterInitializationMode
    set_inputs({...}); get_outputs()     # the connected inputs at t0, in the validated order
    exit_initialization()                # exitInitializationMode
    loop:  set_inputs({...})             # fmi2Set* on inputs at communication point t
           get_outputs()                 # fmi2Get*; consistent with the inputs just set
           do_step(t, h)                 # fmi2DoStep from t to t + h
    terminate()                          # fmi2Terminate + fmi2FreeInstance

A Python component implements ``initialize(t0)`` only: the default ``enter_initialization``
calls it and ``exit_initialization`` does nothing.

Port types are FMI 2.0's: ``Real`` (every Python component's ports), ``Integer``, ``Boolean``,
``String``, ``Enumeration`` (exchanged as its integer item value).

Outputs that feed through from inputs (``feedthrough``) reflect the inputs set at the same
communication point; the master orders components so that this is always possible, and
rejects algebraic loops. Signal names carry units (``pos_x_m``, ``force_y_N``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field

#: Units a port may carry (SI; "1" is dimensionless).
UNITS = ("m", "m/s", "m/s2", "N", "N/m", "N.s/m", "kg", "rad", "rad/s", "N.m", "s", "Hz", "1")


#: FMI 2.0 variable types a port may have.
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


@dataclass(frozen=True)
class Port:
    """One scalar signal of a component: an input, an output or a parameter."""

    name: str
    unit: str
    description: str = ""
    start: float | int | bool | str | None = (
        None  # inputs: None means required (must be connected); parameters: the default
    )
    min: float | None = None  # the declared range (parameters: checked when a system is built)
    max: float | None = None
    type: str = "Real"  # one of TYPES
    declared_type: str | None = None  # Enumeration: the name of its type definition

    @property
    def required(self) -> bool:
        return self.start is None


@dataclass(frozen=True)
class ComponentDescription:
    """Immutable description of a component type: ports, parameters and feedthrough.

    ``feedthrough`` lists the (input, output) pairs with direct feedthrough; ``None`` means
    unknown, and then every output is assumed to depend on every input (safe for loops).
    """

    kind: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    parameters: tuple[Port, ...] = ()
    feedthrough: frozenset[tuple[str, str]] | None = None
    description: str = ""
    _index: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        for group in ("inputs", "outputs", "parameters"):
            for port in getattr(self, group):
                self._index[(group, port.name)] = port

    def input(self, name: str) -> Port | None:
        return self._index.get(("inputs", name))

    def output(self, name: str) -> Port | None:
        return self._index.get(("outputs", name))

    def feeds_through(self, input_name: str, output_name: str) -> bool:
        if self.feedthrough is None:
            return True
        return (input_name, output_name) in self.feedthrough

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.outputs)


class Component(ABC):
    """A running instance of a component. Subclasses set ``description`` and the methods."""

    description: ComponentDescription

    def __init__(self, name: str) -> None:
        self.name = name

    @abstractmethod
    def initialize(self, t0: float) -> None:
        """Set up the experiment at ``t0`` and leave initialisation mode (state at t0)."""

    def enter_initialization(self, t0: float) -> None:
        """Set up the experiment at ``t0`` and enter initialisation mode; inputs set from here on
        are the inputs at t0. Default: ``initialize(t0)``."""
        self.initialize(t0)

    def exit_initialization(self) -> None:  # noqa: B027 - an optional hook, a no-op by default
        """Leave initialisation mode (after the inputs at t0 are set). Default: nothing."""

    @abstractmethod
    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set input values at the current communication point (any subset of inputs)."""

    @abstractmethod
    def get_outputs(self) -> Mapping[str, object]:
        """Output values at the current communication point, after the inputs set there (Python
        components: floats; FMUs: float, int, bool or str by port type)."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance the state from ``t`` to ``t + h`` using the inputs set at ``t``."""

    def terminate(self) -> None:  # noqa: B027 - an optional hook, a no-op by default
        """Release resources; the instance is not used afterwards."""

    def terminate_requested(self) -> bool:
        """True when the component asks the master to stop (FMI's fmi2Terminated status)."""
        return False
