"""FmuComponent: any FMI 2.0 co-simulation FMU as a component, run through fmpy's ``FMU2Slave``.

The model description gives the ports (inputs, outputs, parameters with their FMI type, units
and start values) and the feedthrough (``<ModelStructure><Outputs>``: an output without a
``dependencies`` attribute depends on every input; ``dependencies=""`` on none). Each FMU file
is extracted into the user's private cache (:mod:`~wpl_mbd.components.fmu_cache`:
``$WPL_MBD_FMU_CACHE``, else ``$XDG_CACHE_HOME/wpl-mbd/fmu`` or ``~/.cache/wpl-mbd/fmu``,
mode 0700), one entry per SHA-256 of the file, verified against the file's members on every
load before its library is loaded; a source-only FMU is compiled with ``fmu_build`` into the
fresh extraction, before it is verified (its binary's hash is recorded in the manifest).

Values set before initialisation: parameters (``parameters``) and start values of the other
variables FMI 2.0 lets a master set then (``start``: inputs, and variables with
``initial="exact"`` or ``"approx"``, e.g. a state output), by name, checked against the declared
type (Real: a finite number, Integer: an integer, Boolean: true/false, String: text,
Enumeration: an item name or value); start values also against the declared ``min``/``max``
(the variable's, else its type definition's; a parameter's range is checked by the model
registry when a system file is built). They are set after ``fmi2SetupExperiment`` and before
``fmi2EnterInitializationMode``, as fmpy does; inputs are set again in initialisation mode.

Every FMI call goes through one checked wrapper (``_Fmi.bind``) that raises
:class:`~wpl_mbd.errors.ComponentError` naming the FMI function, the status and the instance,
with the FMU's last log messages. The step loop uses preallocated ctypes arrays.

An FMU's code that ends the process (``exit()`` inside an FMI call) does not end it silently:
every FMI call records itself in :data:`_IN_CALL` (the component, the call; the time is the
component's), and a C-level exit handler (glibc's ``__cxa_atexit``, registered when the first FMU
library is loaded) writes the one line ``error: component 'X' at t = ... s: the process ended
inside its call fmi2DoStep (the FMU's code called exit(0)); ...`` to stderr and ends the process
with the FMU's exit status, or :data:`EXIT_INSIDE_FMU` (70) when that was 0. At a normal exit the
handler is removed (``__cxa_finalize``) before the interpreter is torn down. In an isolated FMU's
child process (``fmu_isolated``) the handler stays silent: the parent reports the child's end.
Elsewhere than glibc there is no handler (an ``exit()`` inside an FMU ends the process as before).

Exchange by position (:class:`~wpl_mbd.components.array_exchange.ArrayExchange`), for FMUs
whose inputs and outputs are all Real: ``input_setter(names)`` writes the values into the input
array at indices resolved once and sets them with one fmi2SetReal; ``output_values()`` is one
fmi2GetReal into the output array, returned as a list. FMUs with other port types exchange dicts.
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import dataclasses
import io
import logging
import math
import multiprocessing
import numbers
import os
import platform
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn, cast

from wpl_mbd.components import fmu_cache
from wpl_mbd.components.array_exchange import ArrayExchange
from wpl_mbd.components.fmu_check import REQUIRED_FUNCTIONS, check_fmu_file
from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.errors import ComponentError, ConfigError

_log = logging.getLogger("wpl_mbd.fmu")

STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
_FMI2_TERMINATED = 3  # fmi2StatusKind fmi2Terminated

#: The unit of an FMU variable that declares none (FMI 2.0: unspecified, not dimensionless).
UNSPECIFIED = ""

#: FMU unit spellings mapped to the protocol's unit strings (protocol.UNITS); others are kept.
UNIT_ALIASES = {
    "": "1",
    "-": "1",
    "1/1": "1",
    "m/s^2": "m/s2",
    "m/s/s": "m/s2",
    "m.s-2": "m/s2",
    "m/s**2": "m/s2",
    "m.s-1": "m/s",
    "rad.s-1": "rad/s",
    "Nm": "N.m",
    "N*m": "N.m",
    "N m": "N.m",
    "m.N": "N.m",
    "N*s/m": "N.s/m",
    "Ns/m": "N.s/m",
    "N.s.m-1": "N.s/m",
    "N.m-1": "N/m",
    "N*m^-1": "N/m",
    "sec": "s",
}


def fmu_unit(unit: str | None) -> str:
    """Protocol unit string for an FMU unit name; no unit declared: "" (FMI 2.0: unspecified, which
    connects to any unit, see ``cosim.graph``)."""
    if unit is None:
        return UNSPECIFIED
    return UNIT_ALIASES.get(unit.strip(), unit.strip())


@dataclass(frozen=True)
class FmuVariable:
    """One scalar variable of an FMU, as far as the component needs it."""

    name: str
    value_reference: int
    type: str  # "Real", "Integer", "Boolean", "Enumeration", "String"
    causality: str
    variability: str
    unit: str
    start: float | int | bool | str | None  # typed: Real float, Integer/Enumeration int, Boolean bool, String str
    description: str = ""
    initial: str | None = None
    min: float | None = None  # declared bounds (the variable's, else its type definition's)
    max: float | None = None
    declared_type: str | None = None
    items: tuple[tuple[str, int], ...] = ()  # Enumeration: (name, value) of each item

    @property
    def settable_before_initialization(self) -> bool:
        """FMI 2.0: inputs, and non-constant variables with initial exact or approx."""
        return self.causality == "input" or (self.variability != "constant" and self.initial in ("exact", "approx"))


@dataclass(frozen=True)
class FmuInfo:
    """An extracted FMU: where it is, what it declares, and its component description."""

    path: Path
    digest: str
    unzip_dir: Path
    model_description: Any  # fmpy.model_description.ModelDescription (fmpy has no type information)
    variables: Mapping[str, FmuVariable]
    description: ComponentDescription

    @property
    def model_identifier(self) -> str:
        return self.model_description.coSimulation.modelIdentifier


_infos: dict[tuple, FmuInfo] = {}

#: FMI 2.0 C types by value group (fmi2Real, fmi2Integer, fmi2Boolean, fmi2String).
_GROUPS = ("Real", "Integer", "Boolean", "String")
_GROUP_OF = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}
_CTYPES: dict[str, type[ctypes._SimpleCData[Any]]] = {
    "Real": ctypes.c_double,
    "Integer": ctypes.c_int,
    "Boolean": ctypes.c_int,
    "String": ctypes.c_char_p,
}
_FROM_BUFFER: dict[str, Callable[[Any], object]] = {
    "Integer": int,
    "Boolean": bool,
    "String": lambda b: (b or b"").decode("utf-8", "replace"),
}


def _to_buffer(group: str, value):
    """A typed value (or None: the zero of its type) as stored in a ctypes array of ``group``."""
    if group == "Real":
        return float(value or 0.0)
    if group == "String":
        return (value or "").encode("utf-8")
    return int(value or 0)


def _start(v):
    if v.start is None:
        return None
    if v.type == "Boolean":
        return str(v.start).strip().lower() in ("true", "1")
    if v.type == "String":
        return str(v.start)
    if v.type in ("Integer", "Enumeration"):
        return int(v.start)
    return float(v.start)


def _bound(v, key: str) -> float | None:
    text = getattr(v, key, None)
    if text is None and v.declaredType is not None:
        text = getattr(v.declaredType, key, None)
    return None if text is None else float(text)


def _variable(v) -> FmuVariable:
    unit = v.unit if v.unit is not None else (v.declaredType.unit if v.declaredType is not None else None)
    declared = v.declaredType.name if v.declaredType is not None else None
    items = (
        tuple((i.name, int(i.value)) for i in v.declaredType.items)
        if v.type == "Enumeration" and v.declaredType is not None
        else ()
    )
    return FmuVariable(
        v.name,
        v.valueReference,
        v.type,
        v.causality,
        v.variability,
        fmu_unit(unit),
        _start(v),
        v.description or "",
        v.initial,
        _bound(v, "min"),
        _bound(v, "max"),
        declared,
        items,
    )


def _binary_build(archive: fmu_cache.Archive, md, component: str) -> fmu_cache.Build | None:
    """How the cache compiles the FMU's sources when it ships no binary for this platform (None: it does).

    The binary is compiled into the fresh extraction, before the cache verifies it and records its hash."""
    from wpl_mbd import fmu_build

    plat, ext = fmu_build.platform_binary()
    library = f"binaries/{plat}/{md.coSimulation.modelIdentifier}{ext}"
    if library in archive.files:
        return None
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles if md.buildConfigurations else []
    if not files:
        raise ComponentError(component, None, f"FMU '{md.modelName}' has no binary for {plat} and no sources")

    def make(folder: Path) -> None:
        sources = folder / "sources"
        fmu_build.compile_shared_library(
            [sources / f for f in files], [fmu_build.fmi_include_dir(), sources], folder / library
        )

    return fmu_cache.Build((library,), make)


def load_fmu(fmu: str | os.PathLike, component: str = "?") -> FmuInfo:
    """Read and extract an FMI 2.0 co-simulation FMU (cached per file content)."""
    from fmpy import read_model_description

    path = Path(fmu).resolve()
    try:
        st = path.stat()
    except OSError as e:
        raise ComponentError(component, None, f"cannot read FMU {path}: {e}") from e
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key in _infos:
        return _infos[key]
    check_fmu_file(path, component)  # one-line errors for a bad file, before extracting or loading it
    try:
        archive = fmu_cache.Archive.read(path)  # read once: the hash, the members and the extraction agree
        digest = archive.digest
        for info in _infos.values():
            if info.digest == digest:  # the same content under another path: share the parse, keep this path
                info = _infos[key] = dataclasses.replace(info, path=path)
                return info
        md = read_model_description(io.BytesIO(archive.data))
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            raise ComponentError(
                component,
                None,
                f"{path} is not an FMI 2.0 co-simulation FMU "
                f"(fmiVersion {md.fmiVersion}, coSimulation: {md.coSimulation is not None})",
            )
        unzip_dir = fmu_cache.extracted(archive, _binary_build(archive, md, component))
    except fmu_cache.CacheError as e:
        raise ComponentError(component, None, str(e)) from None
    variables = {v.name: _variable(v) for v in md.modelVariables}
    info = FmuInfo(path, digest, unzip_dir, md, variables, _describe(md, variables))
    _infos[key] = info
    return info


def _describe(md, variables: Mapping[str, FmuVariable]) -> ComponentDescription:
    def ports(causality):
        return tuple(
            Port(
                v.name,
                v.unit,
                v.description,
                v.start if causality != "output" else None,
                min=v.min,
                max=v.max,
                type=v.type,
                declared_type=v.declared_type if v.type == "Enumeration" else None,
            )
            for v in variables.values()
            if v.causality == causality
        )

    inputs, outputs = ports("input"), ports("output")
    input_names = [p.name for p in inputs]
    listed = {u.variable.name: u for u in md.outputs}
    feedthrough: frozenset[tuple[str, str]] | None = None
    if all(p.name in listed for p in outputs):
        pairs: set[tuple[str, str]] = set()
        for out in outputs:
            deps = listed[out.name].dependencies
            names = input_names if deps is None else [d.name for d in deps if d.causality == "input"]
            pairs.update((i, out.name) for i in names)
        feedthrough = frozenset(pairs)
    return ComponentDescription(
        kind=f"fmu:{md.coSimulation.modelIdentifier}",
        inputs=inputs,
        outputs=outputs,
        parameters=ports("parameter"),
        feedthrough=feedthrough,
        description=md.description or "",
    )


def describe_fmu(fmu: str | os.PathLike) -> ComponentDescription:
    """The ComponentDescription of an FMU file, without instantiating it."""
    return load_fmu(fmu).description


# ---------------------------------------------------------------- the process ended inside an FMU call

#: Exit status when an FMU's code calls exit(0) inside an FMI call (EX_SOFTWARE of sysexits.h); an
#: FMU's nonzero status is kept.
EXIT_INSIDE_FMU = 70


class _InCall:
    """The FMI call in progress in this process: ``owner`` (the FmuComponent, None between calls) and ``call``."""

    __slots__ = ("owner", "call")

    def __init__(self) -> None:
        self.owner: FmuComponent | None = None
        self.call = ""


_IN_CALL = _InCall()
#: glibc calls a ``__cxa_atexit`` function with its argument and the exit status.
_EXIT_HANDLER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)
_exit_guard: tuple | None = None  # (handler, its handle, __cxa_finalize) once registered; () where none can be


def _process_exit(_arg, status: int) -> None:
    """The C exit handler: inside an FMI call, the line naming the component, the call and the time, then
    ``os._exit`` (so no other exit code runs on a state the FMU left halfway)."""
    owner = _IN_CALL.owner
    if owner is None:
        return
    if multiprocessing.current_process().name == f"fmu-{owner.name}":  # fmu_isolated's child: its parent reports
        return
    code = status if status else EXIT_INSIDE_FMU
    call = _IN_CALL.call
    where = f"inside its call {call}" if call.startswith("fmi2") else f"while {call}"
    kept = "a run folder keeps the samples recorded before it, " if owner._time is not None else ""
    detail = (
        f"the process ended {where} (the FMU's code called exit({status})); exit status {code}; "
        f"{kept}isolate = true on the component makes this an error of the run"
    )
    line = f"error: {ComponentError(owner.name, owner._time, detail)}\n"
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed or broken stream: the line below still goes out
            pass
    try:
        prefix = "\r\x1b[K" if sys.stderr.isatty() else ""  # over a progress bar's unfinished line
    except Exception:
        prefix = ""
    try:
        os.write(2, (prefix + line).encode("utf-8", "replace"))
    finally:
        os._exit(code)


def _arm_exit_guard() -> None:
    """Register :func:`_process_exit` with the C library, once per process (glibc only)."""
    global _exit_guard
    if _exit_guard is not None:
        return
    _exit_guard = ()
    if platform.libc_ver()[0] != "glibc":  # elsewhere __cxa_finalize may not remove it (musl: a no-op)
        return
    try:
        libc = ctypes.CDLL(None)
        register, finalize = libc.__cxa_atexit, libc.__cxa_finalize
    except (OSError, AttributeError):
        return
    handler, handle = _EXIT_HANDLER(_process_exit), ctypes.c_char()  # handle: a unique address, its "DSO"
    register.argtypes = (_EXIT_HANDLER, ctypes.c_void_p, ctypes.c_void_p)
    finalize.argtypes = (ctypes.c_void_p,)
    if register(handler, None, ctypes.addressof(handle)) != 0:
        return
    _exit_guard = (handler, handle, finalize)
    atexit.register(_disarm_exit_guard)


def _disarm_exit_guard() -> None:
    """At a normal exit, while the interpreter still runs: remove the C handler (run now, it does nothing)."""
    global _exit_guard
    guard, _exit_guard = _exit_guard, ()
    _IN_CALL.owner = None
    if guard:
        _handler, handle, finalize = guard
        finalize(ctypes.addressof(handle))


class _Fmi:
    """The one checked path for FMI calls of one instance."""

    def __init__(self, slave, owner: FmuComponent) -> None:
        self._functions = slave._functions
        self._owner = owner

    def bind(self, fname: str):
        """The FMI function ``fname`` wrapped with the status check (fmi2Instantiate/FreeInstance: raw)."""
        f = self._functions[fname]
        owner, track = self._owner, _IN_CALL
        if fname in ("fmi2Instantiate", "fmi2FreeInstance"):  # return a pointer / nothing

            def raw(*args):
                track.owner, track.call = owner, fname
                try:
                    return f(*args)
                finally:
                    track.owner = None

            return raw
        check = self.check

        def call(*args):
            track.owner, track.call = owner, fname
            try:
                status = f(*args)
            finally:
                track.owner = None
            if status:
                check(fname, status)
            return status

        return call

    def check(self, fname: str, status: int) -> None:
        """Log a warning; raise ComponentError for discard, error, fatal, pending (not a terminated step)."""
        owner = self._owner
        label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else f"illegal status {status}"
        if status == 1:
            _log.warning("%s: %s returned fmi2Warning%s", owner.name, fname, owner._log_text())
            return
        if status == 2 and fname == "fmi2DoStep" and owner._step_terminated():
            owner._terminated = True
            return
        owner._failed = True
        raise ComponentError(
            owner.name, owner._time, f"{fname} returned {label} (instance '{owner.instance_name}'){owner._log_text()}"
        )


#: An FMI function of the loaded library (ctypes; returns the fmi2Status).
_FmiFunction = Callable[..., Any]


class FmuComponent(Component, ArrayExchange):
    """An FMI 2.0 co-simulation FMU as a component.

    Parameters
    ----------
    name : str
        Component name (also the default FMI instance name).
    fmu : str or path
        Path of the ``.fmu``, or the name of a wpl-mbd FMU in ``fmus/`` (built on demand).
    parameters : mapping, optional
        Parameter values by name (causality ``parameter``), set before initialisation.
    start : mapping, optional
        Start values of other variables a master may set before initialisation (inputs, and
        variables with ``initial="exact"`` or ``"approx"``), by name.
    instance_name : str, optional
        FMI instance name (default: ``name``).
    required_inputs : iterable of str
        Inputs to mark as required (``Port.start = None``) although the FMU gives a start value.
    logging_on : bool
        Passed to fmi2Instantiate; FMU messages go to the ``wpl_mbd.fmu`` logger.
    """

    # the FMI functions, bound by ``_load`` (``_Fmi.bind``: checked; ``_raw_*``: unchecked)
    _fn_instantiate: _FmiFunction
    _fn_freeinstance: _FmiFunction
    _fn_setupexperiment: _FmiFunction
    _fn_enterinitializationmode: _FmiFunction
    _fn_exitinitializationmode: _FmiFunction
    _fn_terminate: _FmiFunction
    _fn_reset: _FmiFunction
    _fn_dostep: _FmiFunction
    _fn_getreal: _FmiFunction
    _fn_setreal: _FmiFunction
    _fn_getinteger: _FmiFunction
    _fn_setinteger: _FmiFunction
    _fn_getboolean: _FmiFunction
    _fn_setboolean: _FmiFunction
    _fn_getstring: _FmiFunction
    _fn_setstring: _FmiFunction
    _fn_get_bool_status: _FmiFunction
    _raw_setreal: _FmiFunction
    _raw_getreal: _FmiFunction
    _raw_dostep: _FmiFunction
    _check: Callable[[str, int], None]
    _setters: dict[str, _FmiFunction]
    _getters: dict[str, _FmiFunction]

    def __init__(
        self,
        name: str,
        fmu: str | os.PathLike,
        parameters: Mapping[str, object] | None = None,
        *,
        start: Mapping[str, object] | None = None,
        instance_name: str | None = None,
        required_inputs: Iterable[str] = (),
        logging_on: bool = False,
    ) -> None:
        super().__init__(name)
        if isinstance(fmu, str) and not fmu.endswith(".fmu") and os.sep not in fmu and not os.path.exists(fmu):
            from wpl_mbd.fmu_build import ensure_fmu

            fmu = ensure_fmu(fmu)
        self.info = load_fmu(fmu, name)
        self.instance_name = instance_name or name
        self.logging_on = logging_on
        desc = self.info.description
        required = set(required_inputs)
        unknown = required - set(desc.input_names)
        if unknown:
            raise ConfigError(
                str(self.info.path),
                "required_inputs",
                sorted(unknown),
                f"not inputs of FMU '{self.info.model_identifier}'; inputs: {', '.join(desc.input_names)}",
            )
        if required:
            desc = ComponentDescription(
                desc.kind,
                tuple(dataclasses.replace(p, start=None) if p.name in required else p for p in desc.inputs),
                desc.outputs,
                desc.parameters,
                desc.feedthrough,
                desc.description,
            )
        self.description = desc
        self._slave: Any = None  # fmpy's FMU2Slave once loaded
        self._c: Any = None  # the fmi2Component (instance pointer) once instantiated
        self._time: float | None = None
        self._terminated = False
        self._failed = False
        self._messages: collections.deque[str] = collections.deque(maxlen=8)
        self._setup_ports()
        self._parameters: dict[str, object] = {}
        self._start_values: dict[str, object] = {}
        self.set_parameters(parameters or {})
        self.set_start_values(start or {})

    # ---------------------------------------------------------------- set-up

    def _setup_ports(self) -> None:
        v = self.info.variables

        def arrays(names, group):
            sel = [n for n in names if _GROUP_OF[v[n].type] == group]
            vr = (ctypes.c_uint * len(sel))(*(v[n].value_reference for n in sel))
            return sel, vr, (_CTYPES[group] * len(sel))()

        ins, outs = self.description.input_names, self.description.output_names
        # value group -> (names, value references, value buffer)
        self._in: dict[str, tuple[list[str], Any, Any]] = {t: arrays(ins, t) for t in _GROUPS}
        self._out: dict[str, tuple[list[str], Any, Any]] = {t: arrays(outs, t) for t in _GROUPS}
        for t, (sel, _, buf) in self._in.items():  # inputs start at their start values
            for i, n in enumerate(sel):
                buf[i] = _to_buffer(t, v[n].start)
        self._rin_index = {n: i for i, n in enumerate(self._in["Real"][0])}
        self._other_in = {n: (t, i) for t in _GROUPS[1:] for i, n in enumerate(self._in[t][0])}
        self._rout_names = tuple(self._out["Real"][0])
        self._only_real = not any(self._in[t][0] or self._out[t][0] for t in _GROUPS[1:])

    def _checked(self, name: str, value, role: str, check_range: bool = True):
        """``value`` as the FMU's declared type of variable ``name``, within its declared range."""
        var = self.info.variables[name]
        fmu, file = self.info.model_identifier, str(self.info.path)
        what = f"{var.type} {role} of FMU '{fmu}'"
        t = var.type
        typed: float | int | bool | str
        if t == "Real":
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ConfigError(file, name, value, f"a number ({what})")
            typed = float(value)
            if not math.isfinite(typed):
                raise ConfigError(file, name, value, f"a finite number ({what})")
        elif t == "Integer":
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ConfigError(file, name, value, f"an integer ({what})")
            typed = int(value)
            if not -(2**31) <= typed <= 2**31 - 1:
                raise ConfigError(file, name, value, f"an FMI Integer, -2147483648 .. 2147483647 ({what})")
        elif t == "Boolean":
            if not isinstance(value, bool):
                raise ConfigError(file, name, value, f"true or false ({what})")
            typed = value
        elif t == "String":
            if not isinstance(value, str):
                raise ConfigError(file, name, value, f"a string ({what})")
            typed = value
        else:  # Enumeration: an item name or value
            names = dict(var.items)
            if isinstance(value, str) and value in names:
                typed = names[value]
            elif isinstance(value, numbers.Integral) and not isinstance(value, bool) and int(value) in names.values():
                typed = int(value)
            else:
                listed = ", ".join(f"{n!r} ({i})" for n, i in var.items)
                raise ConfigError(file, name, value, f"one of the items {listed} ({what}, type {var.declared_type!r})")
        if (
            check_range
            and t in ("Real", "Integer", "Enumeration")
            and not isinstance(typed, str)  # (it is a number for these types)
            and ((var.min is not None and typed < var.min) or (var.max is not None and typed > var.max))
        ):
            lo = "-inf" if var.min is None else f"{var.min:g}"
            hi = "inf" if var.max is None else f"{var.max:g}"
            raise ConfigError(file, name, value, f"outside the declared range of {what}: min = {lo}, max = {hi}")
        return typed

    def _settable_names(self) -> list[str]:
        return sorted(
            n for n, v in self.info.variables.items() if v.settable_before_initialization and v.causality != "parameter"
        )

    def set_parameters(self, values: Mapping[str, object]) -> None:
        """Set parameter values by name (applied at the next initialisation); checks names and types.

        Declared ranges of parameters are checked by the model registry when a system file is
        built (``wpl_mbd.assembly.registry.check_parameters``) and, for our FMUs, by the FMU itself."""
        params = {p.name for p in self.description.parameters}
        fmu, file = self.info.model_identifier, str(self.info.path)
        checked = {}
        for name, value in values.items():
            var = self.info.variables.get(name)
            if name not in params:
                if var is None:
                    what = f"not a parameter of FMU '{fmu}'"
                elif var.settable_before_initialization:
                    what = f"{var.causality} of FMU '{fmu}', not a parameter (give its value under start)"
                else:
                    what = f"{var.causality} of FMU '{fmu}', not a parameter"
                raise ConfigError(file, name, value, f"{what}; parameters: {', '.join(sorted(params))}")
            checked[name] = self._checked(name, value, "parameter", check_range=False)
        self._parameters.update(checked)

    quiet = False  # True: the FMU's log messages are kept (and quoted in errors), not logged

    def check_initialization(self) -> None:
        """Initialise a throw-away instance with this component's parameters and start values, so
        that values the FMU itself refuses (its own checks beyond min/max) fail before any work."""
        probe = FmuComponent(
            self.name,
            self.info.path,
            self._parameters,
            start=self._start_values,
            instance_name=f"{self.instance_name}-preflight",
        )
        probe.quiet = True
        try:
            probe.initialize(0.0)
        finally:
            probe.terminate()

    def set_start_values(self, values: Mapping[str, object]) -> None:
        """Set start values of inputs and of variables with initial exact/approx (not parameters) by name."""
        fmu, file = self.info.model_identifier, str(self.info.path)
        checked = {}
        for name, value in values.items():
            var = self.info.variables.get(name)
            if var is None:
                raise ConfigError(
                    file,
                    name,
                    value,
                    f"not a variable of FMU '{fmu}'; variables that take a start "
                    f"value: {', '.join(self._settable_names())}",
                )
            if var.causality == "parameter":
                raise ConfigError(file, name, value, f"a parameter of FMU '{fmu}': give it under parameters")
            if not var.settable_before_initialization:
                raise ConfigError(
                    file,
                    name,
                    value,
                    f"{var.causality} of FMU '{fmu}' with initial = "
                    f"{var.initial!r}: FMI 2.0 lets a master set only inputs and variables with "
                    f"initial = 'exact' or 'approx'; those are: {', '.join(self._settable_names())}",
                )
            checked[name] = self._checked(name, value, var.causality if var.causality == "input" else "variable")
        self._start_values.update(checked)
        for name, typed in checked.items():
            if self.info.variables[name].causality == "input":
                self._store_input(name, typed)

    @property
    def parameters(self) -> dict[str, object]:
        """Parameter values set so far (the FMU's start values apply to the others)."""
        return dict(self._parameters)

    @property
    def start_values(self) -> dict[str, object]:
        """Start values of non-parameter variables set so far."""
        return dict(self._start_values)

    def _make_callbacks(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        messages, name, owner = self._messages, self.name, self

        def logger(env, instance, status, category, message):
            # ctypes cannot read C varargs: the message is the format string; wpl-mbd FMUs pre-format it
            text = (message or b"").decode("utf-8", "replace").replace("%%", "%")
            messages.append(text)
            if owner.quiet:  # a preflight probe: its error quotes the messages
                return
            level = logging.ERROR if status >= 3 else logging.WARNING if status >= 1 else logging.DEBUG
            _log.log(level, "%s [%s] %s", name, (category or b"").decode("utf-8", "replace"), text)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        return cb

    def _log_text(self) -> str:
        return "; FMU log: " + " | ".join(self._messages) if self._messages else ""

    def _step_terminated(self) -> bool:
        value = ctypes.c_int(0)
        _IN_CALL.owner, _IN_CALL.call = self, "fmi2GetBooleanStatus"
        try:
            status = self._fn_get_bool_status(self._c, _FMI2_TERMINATED, ctypes.byref(value))
        finally:
            _IN_CALL.owner = None
        return status == 0 and bool(value.value)

    def _load(self) -> None:
        from fmpy.fmi2 import FMU2Slave

        md = self.info.model_description
        _arm_exit_guard()  # before the library's code first runs (its constructors, at loading)
        _IN_CALL.owner, _IN_CALL.call = self, "loading the FMU library"
        try:
            self._slave = FMU2Slave(
                guid=md.guid,
                unzipDirectory=str(self.info.unzip_dir),
                modelIdentifier=self.info.model_identifier,
                instanceName=self.instance_name,
            )
        except Exception as e:  # fmpy raises bare Exception / AttributeError for missing functions
            raise ComponentError(self.name, None, f"cannot load the FMU library of '{md.modelName}': {e}") from e
        finally:
            _IN_CALL.owner = None
        fmi = _Fmi(self._slave, self)
        for fname in (*REQUIRED_FUNCTIONS, "fmi2GetString", "fmi2SetString"):
            if fname != "fmi2GetBooleanStatus":  # bound raw below
                setattr(self, "_fn_" + fname[4:].lower(), fmi.bind(fname))
        self._fn_get_bool_status = self._slave._functions["fmi2GetBooleanStatus"]  # used inside the check itself
        # the step loop's calls unwrapped, each followed by ``if status: check(name, status)``
        self._check = fmi.check
        raw = self._slave._functions
        self._raw_setreal, self._raw_getreal, self._raw_dostep = (
            raw["fmi2SetReal"],
            raw["fmi2GetReal"],
            raw["fmi2DoStep"],
        )
        self._callbacks = self._make_callbacks()
        self._setters = {
            "Real": self._fn_setreal,
            "Integer": self._fn_setinteger,
            "Boolean": self._fn_setboolean,
            "String": self._fn_setstring,
        }
        self._getters = {
            "Real": self._fn_getreal,
            "Integer": self._fn_getinteger,
            "Boolean": self._fn_getboolean,
            "String": self._fn_getstring,
        }

    # ---------------------------------------------------------------- protocol

    def initialize(self, t0: float) -> None:
        """``enter_initialization(t0)`` then ``exit_initialization()`` with the inputs set so far."""
        self.enter_initialization(t0)
        self.exit_initialization()

    def enter_initialization(self, t0: float) -> None:
        """Instantiate (or reset), setupExperiment, set parameters and start values,
        enterInitializationMode, set the inputs stored so far."""
        if self._slave is None:
            self._load()
        self._time = t0
        self._terminated = False
        self._failed = False
        if self._c is None:
            md = self.info.model_description
            resources = (self.info.unzip_dir / "resources").as_uri().encode()
            self._c = self._fn_instantiate(
                self.instance_name.encode(),
                1,
                md.guid.encode(),
                resources,
                ctypes.byref(self._callbacks),
                0,
                1 if self.logging_on else 0,
            )
            if not self._c:
                raise ComponentError(
                    self.name, t0, f"fmi2Instantiate returned NULL (instance '{self.instance_name}'){self._log_text()}"
                )
        else:
            self._fn_reset(self._c)
        c = self._c
        self._fn_setupexperiment(c, 0, 0.0, t0, 0, 0.0)
        self._apply_start_values()
        self._fn_enterinitializationmode(c)
        self._push_inputs()

    def exit_initialization(self) -> None:
        """fmi2ExitInitializationMode."""
        if self._c is None:
            self._not_initialized("exit_initialization")
        self._fn_exitinitializationmode(self._c)

    def _apply_start_values(self) -> None:
        for name, value in {**self._parameters, **self._start_values}.items():
            var = self.info.variables[name]
            group = _GROUP_OF[var.type]
            buf = (_CTYPES[group] * 1)(_to_buffer(group, value))
            self._setters[group](self._c, (ctypes.c_uint * 1)(var.value_reference), 1, buf)

    def _push_inputs(self) -> None:
        for t in _GROUPS:
            sel, vr, buf = self._in[t]
            if sel:
                self._setters[t](self._c, vr, len(sel), buf)

    def set_inputs(self, values: Mapping[str, object]) -> None:
        """fmi2SetReal (and Integer/Boolean/String) of the given inputs; other inputs keep their last value.

        Before ``initialize`` the values are only stored; they are set in initialisation mode.
        Values must have the input's type: an Integer input takes integral values only, a
        Boolean input 0/1 or a bool, a String input text, an Enumeration input an item value.
        """
        buf, index = self._in["Real"][2], self._rin_index
        try:
            for k, v in values.items():
                buf[index[k]] = v
        except KeyError:
            for k, v in values.items():
                self._store_input(k, v)
        except TypeError:
            for k, v in values.items():
                self._store_input(k, v)
        if self._c is None:
            return
        if self._only_real:
            sel, vr, _ = self._in["Real"]
            self._fn_setreal(self._c, vr, len(sel), buf)
        else:
            self._push_inputs()

    def _store_input(self, k: str, v) -> None:
        if k in self._rin_index:
            if isinstance(v, (str, bytes)) or not isinstance(v, numbers.Real):
                raise ComponentError(self.name, self._time, f"set_inputs: Real input '{k}' got {v!r}")
            self._in["Real"][2][self._rin_index[k]] = v
            return
        if k not in self._other_in:
            raise ComponentError(
                self.name,
                self._time,
                f"set_inputs: '{k}' is not an input of FMU "
                f"'{self.info.model_identifier}'; inputs: {', '.join(self.description.input_names)}",
            )
        t, i = self._other_in[k]
        var = self.info.variables[k]
        bad = None
        if t == "String":
            if not isinstance(v, str):
                bad = "text"
        # cast: typing's float stands for numbers.Real (PEP 484), whose typeshed stub lacks __int__
        elif not (isinstance(v, numbers.Real) and math.isfinite(v) and v == int(cast(float, v))):
            bad = "an integral value" if t == "Integer" else "0/1 or true/false"
        elif t == "Boolean" and int(cast(float, v)) not in (0, 1):
            bad = "0/1 or true/false"
        elif var.type == "Enumeration" and int(cast(float, v)) not in dict(var.items).values():
            bad = "one of the item values " + ", ".join(f"{i} ({n})" for n, i in var.items)
        if bad is not None:
            hint = " (a Real source needs a declared conversion)" if t != "String" else ""
            raise ComponentError(
                self.name, self._time, f"set_inputs: {var.type} input '{k}' got {v!r}, needs {bad}{hint}"
            )
        self._in[t][2][i] = _to_buffer(t, v)

    def get_outputs(self) -> dict[str, object]:
        """fmi2GetReal (and Integer/Boolean/String) of every output: float, int, bool, str."""
        if self._c is None:
            self._not_initialized("get_outputs")
        sel, vr, buf = self._out["Real"]
        self._fn_getreal(self._c, vr, len(sel), buf)
        out: dict[str, object] = dict(zip(self._rout_names, buf))
        if not self._only_real:
            for t in _GROUPS[1:]:
                sel, vr, buf = self._out[t]
                if sel:
                    self._getters[t](self._c, vr, len(sel), buf)
                    out.update(zip(sel, map(_FROM_BUFFER[t], buf)))
        return out

    def array_exchange(self) -> bool:
        """True when every input and output is Real (the others need their type checks per value)."""
        return self._only_real

    def input_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        """``set(values)``: ``set_inputs(dict(zip(names, values)))`` of Real inputs, indices resolved now."""
        sel, vr, buf = self._in["Real"]
        unknown = [n for n in names if n not in self._rin_index]
        if unknown:
            raise ComponentError(
                self.name,
                self._time,
                f"input_setter: {unknown} are not Real inputs of FMU "
                f"'{self.info.model_identifier}'; Real inputs: {', '.join(sel)}",
            )
        idx = [self._rin_index[n] for n in names]
        n_all = len(sel)
        track = _IN_CALL
        if idx and idx == list(range(idx[0], idx[0] + len(idx))):  # consecutive (or all): views of that range, one call
            n, offset = len(idx), idx[0]
            vr_part = (ctypes.c_uint * n).from_buffer(vr, offset * ctypes.sizeof(ctypes.c_uint))
            buf_part = (ctypes.c_double * n).from_buffer(buf, offset * ctypes.sizeof(ctypes.c_double))

            def set_values(values: Sequence[float]) -> None:
                # writes into buf: the held inputs stay whole
                buf_part[:] = values  # type: ignore[call-overload]  # ctypes takes any sequence (typeshed: list only)
                if self._c is not None:
                    track.owner, track.call = self, "fmi2SetReal"
                    try:
                        status = self._raw_setreal(self._c, vr_part, n, buf_part)
                    finally:
                        track.owner = None
                    if status:
                        self._check("fmi2SetReal", status)
        else:

            def set_values(values: Sequence[float]) -> None:
                if len(values) != len(idx):  # as the slice paths: no silent truncation
                    raise ValueError(f"{len(values)} values for the {len(idx)} inputs {list(names)}")
                for i, v in zip(idx, values):
                    buf[i] = v
                if self._c is not None:
                    track.owner, track.call = self, "fmi2SetReal"
                    try:
                        status = self._raw_setreal(self._c, vr, n_all, buf)
                    finally:
                        track.owner = None
                    if status:
                        self._check("fmi2SetReal", status)

        return set_values

    def output_values(self) -> list:
        """fmi2GetReal of every output (all Real), as a list in description order."""
        if self._c is None:
            self._not_initialized("output_values")
        sel, vr, buf = self._out["Real"]
        track = _IN_CALL
        track.owner, track.call = self, "fmi2GetReal"
        try:
            status = self._raw_getreal(self._c, vr, len(sel), buf)
        finally:
            track.owner = None
        if status:
            self._check("fmi2GetReal", status)
        return buf[:]

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep(t, h); a discarded step with fmi2Terminated set requests termination."""
        if self._c is None:
            self._not_initialized("do_step")
        self._time = t
        track = _IN_CALL
        track.owner, track.call = self, "fmi2DoStep"
        try:
            status = self._raw_dostep(self._c, t, h, 1)
        finally:
            track.owner = None
        if status:
            self._check("fmi2DoStep", status)
        self._time = t + h

    def _not_initialized(self, method: str) -> NoReturn:
        raise ComponentError(self.name, self._time, f"{method} before initialize (or after terminate)")

    def get_variables(self, names: Iterable[str]) -> dict[str, float]:
        """Current values of any Real/Integer/Boolean variables (e.g. locals), for inspection."""
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        if self._c is None:
            self._not_initialized("get_variables")
        out = {}
        for name in names:
            var = self.info.variables.get(name)
            if var is None or var.type == "String":
                raise ComponentError(
                    self.name,
                    self._time,
                    f"'{name}' is not a Real/Integer/Boolean variable of FMU '{self.info.model_identifier}'",
                )
            vr = (fmi2ValueReference * 1)(var.value_reference)
            if var.type == "Real":
                buf, fn = (fmi2Real * 1)(), self._fn_getreal
            elif var.type == "Boolean":
                buf, fn = (fmi2Boolean * 1)(), self._fn_getboolean
            else:
                buf, fn = (fmi2Integer * 1)(), self._fn_getinteger
            fn(self._c, vr, 1, buf)
            out[name] = float(buf[0])
        return out

    def terminate(self) -> None:
        """fmi2Terminate (when in step mode) and fmi2FreeInstance; safe to call twice."""
        if self._c is None:
            return
        c, self._c = self._c, None
        try:
            if not self._failed:  # in the FMI error state only fmi2FreeInstance is allowed
                self._fn_terminate(c)
        finally:
            self._fn_freeinstance(c)
            self._slave.freeLibrary()
            self._slave = None

    def terminate_requested(self) -> bool:
        return self._terminated

    @property
    def log_messages(self) -> list[str]:
        """The FMU's most recent log messages."""
        return list(self._messages)
