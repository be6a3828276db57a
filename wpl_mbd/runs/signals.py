"""SIGTERM handled like Ctrl-C, and interrupts held back while a run writes its results.

``interrupts_as_exceptions()``: SIGINT and SIGTERM raise :class:`Interrupted` (a
KeyboardInterrupt naming the signal), so a terminated run ends like an interrupted one, with its
record kept. Python runs signal handlers only between bytecodes, so a component stuck in native
code (an FMU's call that never returns) would make the process deaf to both: a watchdog thread
sees the signal through ``signal.set_wakeup_fd`` and, when the handler has not run within
``grace_s``, calls ``on_stuck(signal_name)`` and ends the process (exit status 128 + signal). ``deferred_interrupts()``: inside the block a SIGINT or SIGTERM is only noted (one
line on stderr); it is raised when the block is done, so the final write is never cut short.
Both only act in the main thread (elsewhere they do nothing). ``critical()`` marks a short
section (appending a buffer of rows to a file) that an Interrupted waits for: raised at its end.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)
GRACE_S = 3.0
_handled = [0]  # signals whose Python-level handler ran (read by the watchdog)
_critical = [0]  # depth of critical() sections in progress
_held: list[str] = []  # signals that arrived inside a critical section


class Interrupted(KeyboardInterrupt):
    """A SIGINT or SIGTERM; ``signal_name`` says which."""

    def __init__(self, signal_name: str = "SIGINT") -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def _handlers(handler):
    if not _main_thread():
        yield
        return
    previous = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextmanager
def interrupts_as_exceptions(on_stuck=None, grace_s: float = GRACE_S):
    """SIGINT and SIGTERM raise Interrupted in the main thread; with ``on_stuck``, a watchdog ends
    a process whose main thread does not get to the handler within ``grace_s``. Yields an Event:
    ``clear()`` it to disarm the watchdog (e.g. for the final write, where signals are deferred)."""

    def raise_it(signum, frame):
        _handled[0] += 1
        if _critical[0]:
            _held.append(signal.Signals(signum).name)
            return
        raise Interrupted(signal.Signals(signum).name)

    armed = threading.Event()
    armed.set()
    with _handlers(raise_it):
        if on_stuck is None or not _main_thread():
            yield armed
            return
        with _watchdog(on_stuck, grace_s, armed):
            yield armed


@contextmanager
def _watchdog(on_stuck, grace_s: float, armed: threading.Event):
    r, w = os.pipe()
    os.set_blocking(w, False)
    previous = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    stop = threading.Event()

    def watch() -> None:
        seen = _handled[0]
        while True:
            data = os.read(r, 64)
            if stop.is_set() or not data:
                return
            for signum in data:
                seen += 1
                deadline = time.monotonic() + grace_s
                while _handled[0] < seen and time.monotonic() < deadline and not stop.is_set():
                    time.sleep(0.05)
                if stop.is_set():
                    return
                if _handled[0] < seen and armed.is_set():  # the main thread is stuck outside Python
                    name = signal.Signals(signum).name
                    try:
                        on_stuck(name)
                    finally:
                        os._exit(128 + signum)

    thread = threading.Thread(target=watch, name="wpl-mbd-signal-watchdog", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        signal.set_wakeup_fd(previous)
        os.write(w, b"\0")
        thread.join(1.0)
        os.close(w)
        os.close(r)


@contextmanager
def critical():
    """An Interrupted arriving inside the block is raised when the block ends (nested blocks: the outermost)."""
    _critical[0] += 1
    try:
        yield
    finally:
        _critical[0] -= 1
    if not _critical[0] and _held:
        name = _held[0]
        _held.clear()
        raise Interrupted(name)


@contextmanager
def deferred_interrupts(what: str = "the results"):
    """Hold SIGINT/SIGTERM until the block ends, then raise Interrupted for the first one held."""
    held: list[str] = []

    def note(signum, frame):
        _handled[0] += 1
        name = signal.Signals(signum).name
        if not held:
            print(
                f"wpl-mbd: {name} received while writing {what}: it takes effect once the write is done",
                file=sys.stderr,
                flush=True,
            )
        held.append(name)

    with _handlers(note):
        yield
    if held:
        raise Interrupted(held[0])
