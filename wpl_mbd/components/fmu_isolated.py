"""IsolatedFmu: an FMU run in a child process of its own, so its crash cannot take the run with it.

``isolate = true`` on an FMU slot of a system file. The parent keeps the FMU's description
(ports, parameters, checked as for :class:`~wpl_mbd.components.fmu.FmuComponent`); the child
(``multiprocessing`` spawn, one per FMU) loads the library and makes the FMI calls; it loads the
FMU from the parent's cache root, whose entry it verifies again before loading the library
(:mod:`~wpl_mbd.components.fmu_cache`). Values
(Real, Integer, Boolean, String) cross a pipe, pickled: inputs travel with the next request; ``do_step`` is sent
without waiting (isolated FMUs step in parallel) and its result collected by the next call;
``get_outputs`` is one round trip. So a step costs two messages each way. A segfault, abort, ``exit()`` in the FMU, or a call that does not return
within ``step_timeout_s`` (the child is then killed) becomes a
:class:`~wpl_mbd.errors.ComponentError` naming the component, the FMI call and the time; the
master then ends the run with its record kept. The child ignores SIGINT (the parent decides)
and is killed by the kernel if the parent dies.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import pickle
import signal
import struct
import time
from collections.abc import Mapping
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from types import EllipsisType
from typing import NoReturn

from ..errors import ComponentError
from . import fmu_cache
from .protocol import Component

START_TIMEOUT_S = 120.0  # starting the child process and loading the FMU
TERMINATE_WAIT_S = 5.0
PENDING_STEP_WAIT_S = 1.0  # terminate: how long a step still running (after an interrupt) may take
_CALLS = {
    ord("N"): "initialisation (fmi2Instantiate/fmi2SetupExperiment/fmi2EnterInitializationMode)",
    ord("X"): "fmi2ExitInitializationMode",
    ord("S"): "fmi2SetReal (set_inputs)",
    ord("G"): "fmi2GetReal (get_outputs)",
    ord("D"): "fmi2DoStep",
    ord("T"): "fmi2Terminate/fmi2FreeInstance",
    ord("L"): "loading the FMU",
}


def _die_with_parent() -> None:
    try:  # Linux: PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _strip(text: str, name: str) -> str:
    """A child's ComponentError text without its "component 'name' at t = ...:" prefix."""
    head = f"component '{name}'"
    if text.startswith(head):
        return text.partition(": ")[2] or text
    return text


def _serve(conn, spec: dict, op) -> None:
    """The child: one FmuComponent driven by the parent's messages."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    os.environ["WPL_MBD_FMU_CACHE"] = spec["fmu_cache"]  # the parent's cache, checked again here
    from .fmu import FmuComponent

    op.value = ord("L")
    try:
        comp = FmuComponent(
            spec["name"],
            spec["fmu"],
            spec["parameters"],
            instance_name=spec["instance_name"],
            logging_on=spec["logging_on"],
        )
        if spec["start"]:
            comp.set_start_values(spec["start"])
    except Exception as exc:
        conn.send_bytes(b"E" + _strip(f"{exc}", spec["name"]).encode())
        return
    outputs = comp.description.output_names
    conn.send_bytes(b"R")
    while True:
        try:
            msg = conn.recv_bytes()
        except (EOFError, OSError):
            break
        pos, error = 0, None
        while msg[pos] == ord("S"):  # inputs first: length, pickled {name: value}
            op.value = ord("S")
            n = struct.unpack_from("<I", msg, pos + 1)[0]
            values = pickle.loads(msg[pos + 5 : pos + 5 + n])
            pos += 5 + n
            if error is None:
                try:
                    comp.set_inputs(values)
                except Exception as exc:
                    error = exc
        code = msg[pos]
        op.value = code
        try:
            if error is not None:
                raise error
            if code == ord("G"):
                out = comp.get_outputs()
                reply = b"V" + pickle.dumps([out[n] for n in outputs], protocol=5)
            elif code == ord("D"):
                t, h = struct.unpack_from("<dd", msg, pos + 1)
                comp.do_step(t, h)
                reply = b"K" + (b"\x01" if comp.terminate_requested() else b"\x00")
            elif code == ord("N"):
                comp.enter_initialization(struct.unpack_from("<d", msg, pos + 1)[0])
                reply = b"K"
            elif code == ord("X"):
                comp.exit_initialization()
                reply = b"K"
            elif code == ord("T"):
                comp.terminate()
                conn.send_bytes(b"K")
                break
            else:
                reply = b"E" + f"unknown request {msg[pos : pos + 1]!r}".encode()
        except Exception as exc:  # the FMU's own error (a status, a bad value): reported, the child lives on
            text = _strip(str(exc), spec["name"]) if isinstance(exc, ComponentError) else f"{type(exc).__name__}: {exc}"
            reply = b"E" + text.encode()
        op.value = 0
        conn.send_bytes(reply)


def _exit_text(code: int | None) -> str:
    if code is None:
        return "stopped answering"
    if code < 0:
        try:
            return f"was killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}"


class IsolatedFmu(Component):
    """``inner`` (an FmuComponent, not yet initialised) run in a child process.

    ``step_timeout_s`` bounds every FMI call after start-up (None: wait as long as it takes;
    Ctrl-C still stops the run).
    """

    def __init__(self, inner, step_timeout_s: float | None = None) -> None:
        super().__init__(inner.name)
        self.description, self.info = inner.description, inner.info
        self.step_timeout_s = step_timeout_s
        self._spec = {
            "name": inner.name,
            "fmu": str(inner.info.path),
            "parameters": inner.parameters,
            "start": inner.start_values,
            "instance_name": inner.instance_name,
            "logging_on": inner.logging_on,
            "fmu_cache": str(fmu_cache.root_of(inner.info.unzip_dir)),
        }
        self._inputs_declared = set(self.description.input_names)
        self._out_names = self.description.output_names
        # the child, its end of the pipe and the code of the call it is in (a shared int), from _start on
        self._proc: BaseProcess | None = None
        self._conn: Connection | None = None
        self._op: ctypes.c_int | None = None
        self._time: float | None = None
        self._terminated = False
        # (t, deadline or None: no timeout) of a do_step sent, not yet answered
        self._step: tuple[float, float | None] | None = None
        self._inputs: list[bytes] = []  # set_inputs not sent yet

    # ---------------------------------------------------------------- the child
    def _start(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        self._op = ctx.RawValue("i", 0)
        self._proc = ctx.Process(
            target=_serve, args=(child, self._spec, self._op), name=f"fmu-{self.name}", daemon=True
        )
        self._proc.start()
        child.close()
        self._conn = parent
        self._receive(ord("L"), START_TIMEOUT_S)

    def _fail(self, code: int, what: str) -> NoReturn:
        self._kill()
        call = _CALLS.get(code, "an FMI call")
        raise ComponentError(
            self.name, self._time, f"{call}: {what} (isolate = true: the run stopped here, its record is kept)"
        )

    def _receive(self, code: int, timeout: float | None) -> bytes:
        conn, proc, op = self._conn, self._proc, self._op
        assert conn is not None and proc is not None and op is not None  # a request was sent: the child runs
        try:
            ready = True if timeout is None else conn.poll(max(timeout, 0.0))
        except (EOFError, OSError):
            ready = True
        if not ready:
            if code == ord("L"):
                what = f"did not start within {START_TIMEOUT_S:g} s"
            elif self.step_timeout_s is not None:
                what = f"did not return within step_timeout_s = {self.step_timeout_s:g} s"
            else:
                what = f"did not return within {timeout:g} s"
            self._fail(op.value or code, f"{what}; its process was killed")
        try:
            msg = conn.recv_bytes()
        except (EOFError, OSError):
            failed_in = op.value or code
            proc.join(TERMINATE_WAIT_S)
            self._fail(failed_in, f"the FMU's process {_exit_text(proc.exitcode)}")
        if msg[:1] == b"E":
            raise ComponentError(self.name, self._time, msg[1:].decode("utf-8", "replace"))
        return msg

    def _send(self, code: int, payload: bytes = b"") -> None:
        """Send the inputs set since the last message and the request ``code`` in one message."""
        if self._conn is None:
            raise ComponentError(self.name, self._time, f"{_CALLS[code]} before initialize (or after terminate)")
        msg = b"".join(self._inputs) + bytes((code,)) + payload
        self._inputs.clear()
        try:
            self._conn.send_bytes(msg)
        except (BrokenPipeError, OSError):
            proc, op = self._proc, self._op
            assert proc is not None and op is not None  # set with _conn (_start)
            proc.join(TERMINATE_WAIT_S)
            self._fail(op.value or code, f"the FMU's process {_exit_text(proc.exitcode)}")

    def _request(self, code: int, payload: bytes = b"", timeout: float | None | EllipsisType = ...) -> bytes:
        self._collect_step()
        self._send(code, payload)
        return self._receive(code, self.step_timeout_s if timeout is ... else timeout)

    def _collect_step(self) -> None:
        """Wait for the answer of the do_step sent last (its errors carry its time)."""
        if self._step is None:
            return
        t, deadline = self._step
        self._step = None
        now, self._time = self._time, t
        timeout = None if deadline is None else deadline - time.monotonic()
        msg = self._receive(ord("D"), timeout)
        self._terminated = msg[1:2] == b"\x01"
        self._time = now

    def _kill(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.kill()
            self._proc.join(TERMINATE_WAIT_S)
        if self._conn is not None:
            self._conn.close()
        self._conn = None

    # ---------------------------------------------------------------- protocol
    def initialize(self, t0: float) -> None:
        self.enter_initialization(t0)
        self.exit_initialization()

    def enter_initialization(self, t0: float) -> None:
        """Start the child (first time), then instantiate or reset, set up and enter initialisation mode."""
        self._time, self._terminated = t0, False
        if self._conn is None:
            self._start()
        self._request(ord("N"), struct.pack("<d", t0))

    def exit_initialization(self) -> None:
        self._request(ord("X"))

    def set_inputs(self, values: Mapping[str, object]) -> None:
        """Checked here, sent with the next request (get_outputs, do_step)."""
        unknown = [k for k in values if k not in self._inputs_declared]
        if unknown:
            raise ComponentError(
                self.name,
                self._time,
                f"set_inputs: '{unknown[0]}' is not an input; inputs: {', '.join(self.description.input_names)}",
            )
        data = pickle.dumps(dict(values), protocol=5)
        self._inputs.append(b"S" + struct.pack("<I", len(data)) + data)

    def get_outputs(self) -> dict[str, object]:
        msg = self._request(ord("G"))
        return dict(zip(self._out_names, pickle.loads(msg[1:])))

    def do_step(self, t: float, h: float) -> None:
        """Send fmi2DoStep(t, h); its result is collected by the next call (get_outputs, terminate)."""
        self._collect_step()
        self._send(ord("D"), struct.pack("<dd", t, h))
        timeout = self.step_timeout_s
        self._step = (t, None if timeout is None else time.monotonic() + timeout)
        self._time = t + h

    def terminate(self) -> None:
        """fmi2Terminate and fmi2FreeInstance in the child, which then exits (killed if it does not)."""
        if self._conn is None:
            return
        try:
            if self._step is not None:  # after an interrupt the child may still be in (or stuck in) its step
                t, deadline = self._step
                limit = time.monotonic() + PENDING_STEP_WAIT_S
                self._step = (t, limit if deadline is None else min(deadline, limit))
            self._request(ord("T"), timeout=min(self.step_timeout_s or TERMINATE_WAIT_S, TERMINATE_WAIT_S))
        finally:
            self._step = None
            self._kill()

    def terminate_requested(self) -> bool:
        self._collect_step()
        return self._terminated

    @property
    def pid(self) -> int | None:
        """The child's process id while it runs."""
        return self._proc.pid if self._proc is not None and self._proc.is_alive() else None


def isolated(component: Component, cfg) -> Component:
    """``component`` in a child process when its system-file slot says ``isolate = true``."""
    if getattr(cfg, "isolate", False):
        return IsolatedFmu(component, getattr(cfg, "step_timeout_s", None))
    return component
