"""Fixed-step co-simulation master (Gauss-Seidel at each communication point), single- or multi-rate.

Initialisation (FMI 2.0): every component enters initialisation mode at t0; the connected
inputs at t0 are then set, and outputs read, in the system's validated order (an FMU's initial
outputs may depend on its inputs, ``InitialUnknowns``), so each FMU sees u(t0) before
``exitInitializationMode``, as fmpy and fmusim set inputs there; then every component leaves
initialisation mode. Delayed connections carry zeros ("" for String) until the first step.

Each step at time t: in the system's validated order, set each component's inputs whose sources
are already known at t (delayed connections: the values of t - h) and read its outputs; then set
the remaining inputs (from components later in the order, which the validated order guarantees
do not feed through); record; then ``do_step(t, h)`` on every component. Steps are callable one by one
(``initialize``, ``step``, ``finish``, ``terminate``), with ``run`` on top. Each communication
point is recorded once, also the one at which a component asks to stop.

Multi-rate (``multiples``): component c communicates every ``m_c`` base steps (its step is
``m_c h``), as a multi-rate master of an SSP tool does. At base step k the components with
``k % m_c == 0`` are *active*: in the same validated order as above, their inputs are set, their
outputs read, and they step by ``m_c h``; every other component is left alone, its inputs stay
at the values set at its last communication point and its readers get the outputs read there
(zero-order hold both ways). The order restricted to the active components is still a valid
order (a held output is a constant at t), and a loop is an algebraic loop at the points where
all of its components are active, so the system's checks hold across rates unchanged. An
input whose source has not communicated since the component's previous point is not set again
(it holds that value already; the protocol allows setting any subset of inputs). A
delayed connection carries its source's output as it was before the exchange at t: from t - h
for a 1-rate source, the held value from the source's last point before t otherwise. All
components communicate at t0 (k = 0).

Exchange. A component the master knows (:class:`~wpl_mbd.components.array_exchange.ArrayExchange`:
FMUs with Real ports only, the DART Sawyer) is exchanged with by position: its connected inputs
are resolved to a setter once, its outputs come as one list in description order; sources are
(component position, output index). Every other component keeps the protocol's dicts.

Every numeric output is checked for finiteness where it is read, before any input receives it:
a NaN or inf stops the run with a :class:`ComponentError` naming the component, the port and
the time (one ``math.isfinite`` of the sum of a component's outputs per read; the culprit is
looked for only when that sum is not finite).

Recording: every ``record_every`` base steps (``recorder.step_s`` = ``record_every * h``), the
numeric outputs (Real; Integer, Boolean and Enumeration as their values; held outputs as held)
go to ``recorder`` (columns "time_s", "component.port"); String outputs go to
``text_recorder`` (same times, values as text), which is None when no component has a String
output.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from math import isfinite
from numbers import Integral
from typing import Any, TypeAlias, cast

from ..components.array_exchange import ArrayExchange
from ..components.protocol import Component
from ..errors import ComponentError, WplError
from .graph import Connection, System, conversion_function
from .recorder import Recorder
from .text_recorder import TextRecorder

#: Key of an output in what a component returns: its index (array exchange) or its name (dicts).
_Key: TypeAlias = int | str
#: One component's outputs at a point: a list (array exchange) or a dict (the protocol), indexed by its ``_Key``.
_Out: TypeAlias = Any
#: Sets inputs by position (``ArrayExchange.input_setter``).
_Setter: TypeAlias = Callable[[Sequence[float]], None]
#: A multi-rate plan: (active slots with their due early groups, active slots with due late groups, active slots).
_Plan: TypeAlias = "tuple[list[tuple[_Slot, list[_Group]]], list[tuple[_Slot, list[_Group]]], list[_Slot]]"


class _Slot:
    """How the master exchanges with one component (fixed at construction)."""

    __slots__ = (
        "comp",
        "pos",
        "multiple",
        "early",
        "early_names",
        "late",
        "late_names",
        "convert",
        "numeric",
        "array",
        "set_early",
        "set_late",
        "get",
        "index",
        "groups",
    )

    def __init__(self, comp: Component, pos: int, multiple: int, array: bool) -> None:
        self.comp, self.pos, self.multiple, self.array = comp, pos, multiple, array
        self.early: list[tuple[int, _Key, bool]] = []  # (source position, source key, delayed)
        self.early_names: list[str] = []
        self.late: list[tuple[int, _Key]] = []  # (source position, source key)
        self.late_names: list[str] = []
        self.convert: list[tuple[str, Callable[[Any], Any]]] = []  # (input name, function)
        outs = comp.description.outputs
        # key of each output in what the component returns: its index (array) or its name (dict)
        self.index: dict[str, _Key] = {p.name: (i if array else p.name) for i, p in enumerate(outs)}
        # None when every output is numeric, else the keys of the numeric ones
        self.numeric: tuple[_Key, ...] | None = (
            None
            if all(p.type != "String" for p in outs)
            else tuple(self.index[p.name] for p in outs if p.type != "String")
        )
        # array is True only for an ArrayExchange component (Master.__init__)
        self.get: Callable[[], _Out] = cast(ArrayExchange, comp).output_values if array else comp.get_outputs
        self.set_early: _Setter | None = None
        self.set_late: _Setter | None = None
        self.groups: list[_Group] = []  # multi-rate: the inputs by (source rate, delayed, early/late)


class _Group:
    """Multi-rate: inputs of one component whose sources share a rate (and delay, and early/late)."""

    __slots__ = ("names", "entries", "setter", "source_multiple", "delayed", "late")

    def __init__(self, source_multiple: int, delayed: bool, late: bool) -> None:
        self.names: list[str] = []
        self.entries: list[tuple[int, _Key]] = []  # (source position, source key)
        self.setter: _Setter | None = None  # array exchange only
        self.source_multiple, self.delayed, self.late = source_multiple, delayed, late

    def due(self, k: int, multiple: int) -> bool:
        """Whether the values may differ from those set at the component's previous point
        (k - multiple): a source point lies in (k - multiple, k] ((k - 1 - multiple, k - 1] for a
        delayed connection, whose value is the source's before the exchange)."""
        if k == 0:
            return True
        return ((k - 1 if self.delayed else k) % self.source_multiple) < multiple


class _Outputs(Mapping[str, object]):
    """Read-only view of one component's outputs at the last point, by port name."""

    __slots__ = ("_index", "_values")

    def __init__(self, index: dict[str, _Key], values: _Out) -> None:
        self._index, self._values = index, values

    def __getitem__(self, port: str) -> object:
        return self._values[self._index[port]]

    def __iter__(self) -> Iterator[str]:
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)


class _Values(Mapping[str, _Outputs]):
    """Read-only view: component name -> its outputs at the last point (``Master.values``)."""

    __slots__ = ("_slots", "_current")

    def __init__(self, slots: dict[str, _Slot], current: list[_Out]) -> None:
        self._slots, self._current = slots, current

    def __getitem__(self, name: str) -> _Outputs:
        slot = self._slots[name]
        values = self._current[slot.pos]
        if values is None:  # before the first exchange
            raise KeyError(name)
        return _Outputs(slot.index, values)

    def __iter__(self) -> Iterator[str]:
        return iter(self._slots)

    def __len__(self) -> int:
        return len(self._slots)


class Master:
    """``multiples``: component name -> communication step as a multiple of ``step_s`` (default 1)."""

    def __init__(
        self, system: System, step_s: float, record_every: int = 1, multiples: Mapping[str, int] | None = None
    ) -> None:
        if not step_s > 0:
            raise WplError(f"communication step = {step_s!r} s: must be > 0")
        if isinstance(record_every, bool) or not isinstance(record_every, Integral) or record_every < 1:
            raise WplError(f"record_every = {record_every!r}: must be an integer >= 1")
        self.system: System = system
        self.h: float = float(step_s)
        self.record_every: int = int(record_every)
        self.components: list[Component] = [system.components[n] for n in system.order]
        multiples = dict(multiples or {})
        for name, m in multiples.items():
            if name not in system.components:
                raise WplError(f"multiples: unknown component '{name}'; components are {sorted(system.components)}")
            if isinstance(m, bool) or not isinstance(m, Integral) or m < 1:
                raise WplError(
                    f"multiples.{name} = {m!r}: the communication step of '{name}' must be an integer "
                    f"multiple >= 1 of the base step {self.h:g} s"
                )
        self.multiples: dict[str, int] = {c.name: int(multiples.get(c.name, 1)) for c in self.components}
        position = {c.name: i for i, c in enumerate(self.components)}
        slots = [
            _Slot(c, i, self.multiples[c.name], isinstance(c, ArrayExchange) and c.array_exchange())
            for i, c in enumerate(self.components)
        ]
        self._all: list[_Slot] = slots
        self._slots: dict[str, _Slot] = {s.comp.name: s for s in slots}
        self._feeds: dict[str, list[str]] = {}
        for slot in slots:
            for conn in system.connections:
                dc, dp = Connection.split(conn.dst)
                if dc != slot.comp.name:
                    continue
                sc, sp = Connection.split(conn.src)
                self._feeds.setdefault(conn.src, []).append(conn.dst)
                source = self._slots[sc]
                key = source.index[sp]
                if conn.delayed or position[sc] < slot.pos:
                    slot.early.append((source.pos, key, conn.delayed))
                    slot.early_names.append(dp)
                else:
                    slot.late.append((source.pos, key))
                    slot.late_names.append(dp)
                f = conversion_function(conn)
                if f is not None:
                    if slot.array:  # an ArrayExchange component has Real inputs only: no conversion reaches it
                        raise WplError(f"{conn}: '{slot.comp.name}' exchanges arrays and takes no conversion")
                    slot.convert.append((dp, f))
        if any(m != 1 for m in self.multiples.values()):
            self._group_inputs(slots)
        else:  # one rate: every connected input is set at every point, early ones and late ones
            for slot in slots:
                if slot.array:
                    comp = cast(ArrayExchange, slot.comp)  # slot.array: an ArrayExchange component
                    slot.set_early = comp.input_setter(tuple(slot.early_names)) if slot.early else None
                    slot.set_late = comp.input_setter(tuple(slot.late_names)) if slot.late else None
        self._late_all: list[_Slot] = [s for s in slots if s.late]
        self._plans: dict[object, _Plan] = {}
        self._plan_step: int | None = None
        self._plan_now: _Plan | None = None
        self._rates: list[int] = sorted(set(self.multiples.values()))
        self._single_rate: bool = self._rates == [1]
        period = math.lcm(*self._rates)
        # plans by k % period, else by k mod each rate
        self._period: int | None = period if period <= 10000 else None
        self._terminate_checks: list[Callable[[], bool]] = [c.terminate_requested for c in self.components]
        outputs = [(s, p) for s in slots for p in s.comp.description.outputs]
        self._ports: list[tuple[str, str]] = [(s.comp.name, p.name) for s, p in outputs if p.type != "String"]
        self._text_ports: list[tuple[str, str]] = [(s.comp.name, p.name) for s, p in outputs if p.type == "String"]
        self._rec: list[tuple[int, _Key]] = [(s.pos, s.index[p.name]) for s, p in outputs if p.type != "String"]
        self._text_rec: list[tuple[int, _Key]] = [(s.pos, s.index[p.name]) for s, p in outputs if p.type == "String"]
        self.keys: list[str] = [f"{c}.{p}" for c, p in self._ports]
        self.recorder: Recorder = Recorder(self.keys, step_s=self.h * self.record_every)
        self.text_recorder: TextRecorder | None = (
            TextRecorder([f"{c}.{p}" for c, p in self._text_ports]) if self._text_ports else None
        )
        self._outs: list[_Out] = [None] * len(slots)  # per position: its outputs at the last point (dict or list)
        self._values_view: _Values | None = None
        self.t0: float = 0.0
        self.t: float = 0.0
        self.steps: int = 0
        self._current: Component | None = None  # the component being called (for error messages)
        self._exchanged_at: int | None = None  # step index of the last exchange and of the last record
        self._recorded_at: int | None = None

    def _group_inputs(self, slots: list[_Slot]) -> None:
        """Multi-rate: split each component's inputs by the rate of their sources, so that an input
        whose source has not communicated since the component's previous point is not set again
        (it holds that value already)."""
        for slot in slots:
            groups: dict[tuple[bool, int, bool], _Group] = {}
            sides: tuple[tuple[bool, list[tuple[int, _Key, bool]], list[str]], ...] = (
                (False, slot.early, slot.early_names),
                (True, [(sp, sk, False) for sp, sk in slot.late], slot.late_names),  # a late input is not delayed
            )
            for late, entries, names in sides:
                for (sp, sk, delayed), name in zip(entries, names):
                    m = self._all[sp].multiple
                    g = groups.setdefault((late, m, delayed), _Group(m, delayed, late))
                    g.names.append(name)
                    g.entries.append((sp, sk))
            slot.groups = list(groups.values())
            if slot.array:
                comp = cast(ArrayExchange, slot.comp)  # slot.array: an ArrayExchange component
                for g in slot.groups:
                    g.setter = comp.input_setter(tuple(g.names))

    @property
    def values(self) -> Mapping[str, Mapping[str, object]]:
        """Component name -> its outputs at the last communication point (held ones as held)."""
        view = self._values_view
        if view is None or view._current is not self._outs:
            view = self._values_view = _Values(self._slots, self._outs)
        return view

    def _plan(self, k: int) -> _Plan:
        """Multi-rate, at base step ``k``: the active slots in order, each with its early input
        groups that are due; the active slots with late groups due, with those; the active slots.
        Plans repeat with the least common multiple of the rates (k = 0 apart: every input is due)."""
        if k == self._plan_step:
            assert self._plan_now is not None  # set with _plan_step
            return self._plan_now
        key: object
        if k and self._period:
            key = k % self._period
        else:
            key = (k == 0, *(k % m for m in self._rates))
        plan = self._plans.get(key)
        if plan is None:
            active = [s for s in self._all if k % s.multiple == 0]
            early = [(s, [g for g in s.groups if not g.late and g.due(k, s.multiple)]) for s in active]
            late = [(s, groups) for s in active if (groups := [g for g in s.groups if g.late and g.due(k, s.multiple)])]
            plan = (early, late, active)
            if len(self._plans) < 10000:
                self._plans[key] = plan
        self._plan_step, self._plan_now = k, plan
        return plan

    def _zeros(self) -> list[_Out]:
        return [
            [("" if p.type == "String" else 0.0) for p in s.comp.description.outputs]
            if s.array
            else {p.name: ("" if p.type == "String" else 0.0) for p in s.comp.description.outputs}
            for s in self._all
        ]

    def initialize(self, t0: float = 0.0) -> None:
        """Enter initialisation mode everywhere, set the connected inputs at t0, leave it."""
        self.t0 = self.t = float(t0)
        self.steps = 0
        self._exchanged_at = self._recorded_at = None
        for comp in self.components:
            self._call(comp, "enter_initialization", t0)
        self._outs = self._zeros()  # delayed connections carry zeros until the first step
        self._guarded(self._exchange, False)
        self._outs = self._zeros()
        self._exchanged_at = None  # outputs are read again after initialisation mode
        for comp in self.components:
            self._call(comp, "exit_initialization")

    def _call(self, comp, method: str, *args):
        try:
            return getattr(comp, method)(*args)
        except WplError:
            raise
        except Exception as exc:  # a component's own failure, named with where and when
            raise ComponentError(comp.name, self.t, f"{method} failed: {type(exc).__name__}: {exc}") from exc

    def _guarded(self, function, *args):
        self._current = None
        try:
            return function(*args)
        except WplError:
            raise
        except Exception as exc:  # a component's own failure, named with where and when
            name = self._current.name if self._current is not None else "?"
            raise ComponentError(name, self.t, f"{type(exc).__name__}: {exc}") from exc

    def _not_finite(self, slot: _Slot, out: _Out) -> None:
        names = [p.name for p in slot.comp.description.outputs if p.type != "String"]
        for port in names:
            value = out[slot.index[port]]
            if not isfinite(value):
                ref = f"{slot.comp.name}.{port}"
                feeds = self._feeds.get(ref)
                to = f" (it feeds {', '.join(feeds)})" if feeds else ""
                raise ComponentError(
                    slot.comp.name,
                    self.t,
                    f"output '{port}' = {value!r} is not finite{to}; the run stops before the value spreads",
                )

    def _exchange(self, record: bool) -> None:
        """Set inputs and read outputs at the current communication point (and record them)."""
        if not self._single_rate:
            return self._exchange_multi(record)
        active, late = self._all, self._late_all
        previous = self._outs  # delayed connections read these
        current = previous.copy()
        for slot in active:
            comp = self._current = slot.comp
            early = slot.early
            if early:
                values = [(previous if delayed else current)[sp][sk] for sp, sk, delayed in early]
                if slot.array:
                    assert slot.set_early is not None  # set for an array slot with early inputs (one rate)
                    slot.set_early(values)
                else:
                    inputs = dict(zip(slot.early_names, values))
                    for port, f in slot.convert:
                        if port in inputs:
                            inputs[port] = f(inputs[port])
                    comp.set_inputs(inputs)
            out = slot.get()
            numeric = slot.numeric
            if not isfinite(
                sum(out) if slot.array else sum(out.values()) if numeric is None else sum([out[n] for n in numeric])
            ):
                self._not_finite(slot, out)
            current[slot.pos] = out
        for slot in late:
            comp = self._current = slot.comp
            values = [current[sp][sk] for sp, sk in slot.late]
            if slot.array:
                assert slot.set_late is not None  # set for an array slot with late inputs (one rate)
                slot.set_late(values)
            else:
                inputs = dict(zip(slot.late_names, values))
                for port, f in slot.convert:
                    if port in inputs:
                        inputs[port] = f(inputs[port])
                comp.set_inputs(inputs)
        self._outs = current
        self._exchanged_at = self.steps
        if record:
            self._record()

    def _exchange_multi(self, record: bool) -> None:
        """``_exchange`` of a multi-rate system: active components only, due input groups only."""
        early_plan, late_plan, _ = self._plan(self.steps)
        previous = self._outs
        current = previous.copy()  # the outputs of inactive components are held
        for slot, groups in early_plan:
            comp = self._current = slot.comp
            if groups:
                if slot.array:
                    for g in groups:
                        assert g.setter is not None  # set for every group of an array slot
                        g.setter([(previous if g.delayed else current)[sp][sk] for sp, sk in g.entries])
                else:
                    values: dict[str, Any] = {}
                    for g in groups:
                        source = previous if g.delayed else current
                        values.update(zip(g.names, [source[sp][sk] for sp, sk in g.entries]))
                    for port, f in slot.convert:
                        if port in values:
                            values[port] = f(values[port])
                    comp.set_inputs(values)
            out = slot.get()
            numeric = slot.numeric
            if not isfinite(
                sum(out) if slot.array else sum(out.values()) if numeric is None else sum([out[n] for n in numeric])
            ):
                self._not_finite(slot, out)
            current[slot.pos] = out
        for slot, groups in late_plan:
            comp = self._current = slot.comp
            if slot.array:
                for g in groups:
                    assert g.setter is not None  # set for every group of an array slot
                    g.setter([current[sp][sk] for sp, sk in g.entries])
            else:
                values = {}
                for g in groups:
                    values.update(zip(g.names, [current[sp][sk] for sp, sk in g.entries]))
                for port, f in slot.convert:
                    if port in values:
                        values[port] = f(values[port])
                comp.set_inputs(values)
        self._outs = current
        self._exchanged_at = self.steps
        if record:
            self._record()

    def _record(self) -> None:
        current = self._outs
        self.recorder.append(self.t, [current[i][k] for i, k in self._rec])
        if self.text_recorder is not None:
            self.text_recorder.append(self.t, [current[i][k] for i, k in self._text_rec])
        self._recorded_at = self.steps

    def step(self) -> bool:
        """One base step; False once a component asks to stop (the point is recorded, nothing stepped)."""
        self._current = None
        try:
            self._exchange(self.steps % self.record_every == 0 and self._recorded_at != self.steps)
            stop = False
            for requested in self._terminate_checks:
                if requested():
                    stop = True
                    break
            if stop:
                if self._recorded_at != self.steps:  # the last point is always recorded
                    self._record()
                return False
            t, h = self.t, self.h
            if self._single_rate:
                for comp in self.components:
                    self._current = comp
                    comp.do_step(t, h)
            else:
                for slot in self._plan(self.steps)[2]:
                    comp = self._current = slot.comp
                    comp.do_step(t, slot.multiple * h)
        except WplError:
            raise
        except Exception as exc:  # a component's own failure, named with where and when
            name = self._current.name if self._current is not None else "?"
            raise ComponentError(name, self.t, f"{type(exc).__name__}: {exc}") from exc
        self.steps += 1
        self.t = self.t0 + self.steps * self.h
        return True

    def finish(self) -> None:
        """Record the last communication point (the state after the last step), unless it is recorded."""
        if self._recorded_at == self.steps:
            return
        if self._exchanged_at == self.steps:
            self._record()
        else:
            self._guarded(self._exchange, True)

    def run(self, max_steps: int, progress=None) -> int:
        """Step until a component asks to stop or ``max_steps``; returns the steps taken."""
        for _ in range(max_steps):
            if not self.step():
                break
            if progress is not None:
                progress(self)
        return self.steps

    def terminate(self) -> None:
        for comp in self.components:
            self._call(comp, "terminate")
