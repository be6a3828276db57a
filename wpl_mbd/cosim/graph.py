"""A system: named components and the connections between their ports, validated before a run.

Checks: unknown component or port, causality (output -> input), unit mismatch, FMI type
mismatch, an input fed twice, unconnected required inputs, and algebraic loops found exactly
from the direct feedthrough of each (input, output) pair. A connection marked ``delayed``
carries the value of the previous communication point, which breaks a loop where the system
file says so.

Types. A connection joins ports of one FMI type (two Enumeration ports: of one declared type),
or converts exactly: Integer, Boolean or Enumeration -> Real, Boolean -> Integer. A Real ->
Integer or Real/Integer -> Boolean connection changes values, so it is refused unless it
declares its ``conversion``: ``round`` (nearest, halves away from zero), ``floor``, ``ceil``,
``truncate`` (towards zero) to Integer, ``nonzero`` (x != 0) to Boolean. String connects to
String only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..components.protocol import Component
from ..errors import ConnectionError_


@dataclass(frozen=True)
class Connection:
    """``src`` ("component.output") feeds ``dst`` ("component.input")."""

    src: str
    dst: str
    delayed: bool = False
    conversion: str | None = None  # one of CONVERSIONS, for Real -> Integer/Boolean and Integer -> Boolean

    def __str__(self) -> str:
        notes = (["delayed"] if self.delayed else []) + ([f"conversion {self.conversion}"] if self.conversion else [])
        return f"{self.src} -> {self.dst}" + (f" ({', '.join(notes)})" if notes else "")

    @staticmethod
    def split(ref: str) -> tuple[str, str]:
        comp, _, port = ref.partition(".")
        return comp, port


_INT32 = (-(2**31), 2**31 - 1)


def _to_integer(function):
    def convert(x):
        n = function(x)
        if not _INT32[0] <= n <= _INT32[1]:
            raise ValueError(f"{x!r} converts to {n}, outside the FMI Integer range [{_INT32[0]}, {_INT32[1]}]")
        return n

    return convert


def _round_half_away(x: float) -> int:
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


#: The declared conversions: name -> (from types, to type, function).
CONVERSIONS = {
    "round": (("Real",), "Integer", _to_integer(_round_half_away)),
    "floor": (("Real",), "Integer", _to_integer(math.floor)),
    "ceil": (("Real",), "Integer", _to_integer(math.ceil)),
    "truncate": (("Real",), "Integer", _to_integer(math.trunc)),
    "nonzero": (("Real", "Integer"), "Boolean", lambda x: x != 0),
}
#: Type pairs that connect without a conversion (every value arrives unchanged).
EXACT = {("Integer", "Real"), ("Boolean", "Real"), ("Enumeration", "Real"), ("Boolean", "Integer")}


def conversion_function(conn: Connection):
    """The function a connection applies to each value, or None."""
    return CONVERSIONS[conn.conversion][2] if conn.conversion else None


class System:
    """Components plus connections; ``validate`` raises on the first problem, naming it."""

    def __init__(self, components: list[Component], connections: list[Connection], file: str | None = None) -> None:
        self.components = {c.name: c for c in components}
        if len(self.components) != len(components):
            names = [c.name for c in components]
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ConnectionError_(f"component names must be unique, repeated: {dup}", file=file)
        self.connections = list(connections)
        self.file = file
        self.order: list[str] = []
        self.validate()

    def _err(self, message: str, conn: Connection | None = None) -> ConnectionError_:
        return ConnectionError_(message, file=self.file, connection=str(conn) if conn else None)

    def validate(self) -> None:
        fed: dict[str, Connection] = {}
        for conn in self.connections:
            (sc, sp), (dc, dp) = Connection.split(conn.src), Connection.split(conn.dst)
            for comp_name in (sc, dc):
                if comp_name not in self.components:
                    raise self._err(f"unknown component '{comp_name}'; components are {sorted(self.components)}", conn)
            sdesc, ddesc = self.components[sc].description, self.components[dc].description
            src = sdesc.output(sp)
            if src is None:
                kind = "an input" if sdesc.input(sp) else "not a port"
                raise self._err(
                    f"'{conn.src}' is {kind} of '{sc}'; a connection starts at an output: {list(sdesc.output_names)}",
                    conn,
                )
            dst = ddesc.input(dp)
            if dst is None:
                kind = "an output" if ddesc.output(dp) else "not a port"
                raise self._err(
                    f"'{conn.dst}' is {kind} of '{dc}'; a connection ends at an input: {list(ddesc.input_names)}", conn
                )
            if src.unit and dst.unit and src.unit != dst.unit:  # "": an FMU variable without a unit
                raise self._err(f"unit mismatch: '{conn.src}' is in {src.unit!r}, '{conn.dst}' in {dst.unit!r}", conn)
            self._check_types(conn, src, dst)
            if conn.dst in fed:
                raise self._err(f"input '{conn.dst}' is already fed by '{fed[conn.dst].src}'", conn)
            fed[conn.dst] = conn
        for name, comp in self.components.items():
            for port in comp.description.inputs:
                if port.required and f"{name}.{port.name}" not in fed:
                    raise self._err(f"required input '{name}.{port.name}' ({port.unit}) is not connected")
        self.order = self._execution_order()

    def _check_types(self, conn: Connection, src, dst) -> None:
        st, dt = src.type, dst.type
        ends = f"'{conn.src}' is {st}, '{conn.dst}' is {dt}"
        if conn.conversion is not None:
            entry = CONVERSIONS.get(conn.conversion)
            if entry is None:
                raise self._err(f"conversion = {conn.conversion!r}: one of {sorted(CONVERSIONS)}", conn)
            if st not in entry[0] or dt != entry[1]:
                raise self._err(
                    f"conversion = {conn.conversion!r} converts {'/'.join(entry[0])} to {entry[1]}; {ends}", conn
                )
            return
        if st == dt:
            if st == "Enumeration" and src.declared_type != dst.declared_type:
                raise self._err(
                    f"enumeration mismatch: '{conn.src}' is of type {src.declared_type!r}, "
                    f"'{conn.dst}' of type {dst.declared_type!r}",
                    conn,
                )
            return
        if (st, dt) in EXACT:
            return
        if dt == "Integer" and st == "Real":
            hint = (
                "a Real value would be truncated; declare how to convert it on the connection: "
                'conversion = "round" (or "floor", "ceil", "truncate")'
            )
        elif dt == "Boolean" and st in ("Real", "Integer"):
            hint = 'declare conversion = "nonzero" on the connection to pass x != 0'
        else:
            hint = f"no conversion from {st} to {dt}"
        raise self._err(f"type mismatch: {ends}; {hint}", conn)

    def _execution_order(self) -> list[str]:
        """Topological order of components over feedthrough edges; an algebraic loop is an error."""
        # port graph: node "comp.output"; edge src output -> every output of dst fed through from dst input
        edges: dict[str, list[str]] = {}
        for conn in self.connections:
            if conn.delayed:
                continue
            dc, dp = Connection.split(conn.dst)
            desc = self.components[dc].description
            outs = [f"{dc}.{o}" for o in desc.output_names if desc.feeds_through(dp, o)]
            edges.setdefault(conn.src, []).extend(outs)
        loop = _find_cycle(edges)
        if loop:
            raise self._err(
                "algebraic loop: " + " -> ".join(loop) + "; break it by marking one "
                "connection in the loop `delayed = true` in the system file"
            )
        # component order: a component comes after every component that feeds it through
        deps: dict[str, set[str]] = {name: set() for name in self.components}
        for conn in self.connections:
            if conn.delayed:
                continue
            sc, _ = Connection.split(conn.src)
            dc, dp = Connection.split(conn.dst)
            desc = self.components[dc].description
            if sc != dc and any(desc.feeds_through(dp, o) for o in desc.output_names):
                deps[dc].add(sc)
        order: list[str] = []
        remaining = dict(deps)
        while remaining:
            ready = [n for n, d in remaining.items() if d <= set(order)]
            if not ready:  # port graph is acyclic but components are coupled both ways
                raise self._err(
                    "components " + ", ".join(sorted(remaining)) + " feed each other through "
                    "different ports; mark one connection `delayed = true`"
                )
            order.extend(ready)
            for n in ready:
                del remaining[n]
        return order


def _find_cycle(edges: dict[str, list[str]]) -> list[str] | None:
    """A cycle of the directed graph as a node list (first node repeated at the end), or None."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        colour[node] = GREY
        stack.append(node)
        for nxt in edges.get(node, ()):
            c = colour.get(nxt, WHITE)
            if c == GREY:
                return stack[stack.index(nxt) :] + [nxt]
            if c == WHITE:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        colour[node] = BLACK
        return None

    for node in list(edges):
        if colour.get(node, WHITE) == WHITE:
            found = visit(node)
            if found:
                return found
    return None
