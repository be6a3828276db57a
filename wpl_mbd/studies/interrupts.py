"""Ctrl-C and SIGTERM during a sweep: exit status 130 whenever they arrive, the dataset intact.

Python runs a signal handler between two bytecodes of the main thread, wherever that is. A
handler that raises KeyboardInterrupt can therefore raise inside a finalizer (a weakref callback
such as multiprocessing's ``Finalize`` of a finished case's process, a ``__del__``), where the
exception is printed ("Exception ignored in: <Finalize object, dead>") and dropped: the sweep
went on and exited 0. Or halfway through ``Process.start()``: a case process that nobody
terminates (the interpreter then waits for it at exit).

So the sweep's handler (:class:`SweepSignals`) never loses a signal: it records the first one
and wakes the driver (a byte on a pipe that the executor's wait includes). It raises
(:class:`SweepInterrupted`, a KeyboardInterrupt naming the signal) only
outside ``deferred()`` blocks: in the set-up and the summary, where an exception anywhere is
harmless (nothing is written, or written atomically). Inside ``deferred()`` (the executor:
starting, running and recording cases, shutting down) the driver checks the record at its own
points (``check()``) and stops there; and the command checks it once more before it prints its
last line and returns its status, so a signal whose exception was swallowed still counts.

Tests only: ``WPL_MBD_SWEEP_SIGNAL_AT="PHASE[@N][+MS][/SIGTERM][~finalizer]"`` makes the sweep
send itself the signal (SIGINT unless named) the N-th time (default 1) it reaches PHASE
(:func:`checkpoint`), MS milliseconds later from a timer thread, or from inside a
multiprocessing ``Finalize`` callback run there (``~finalizer``). The phases, in order:
``setup``, ``expanded``, ``opened``, ``executor``, ``case-started``, ``case-result``,
``write``, ``write-tmp``, ``written``, ``shutdown``, ``finished``, ``summary``,
``summary-written``, ``final``.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from ..runs.signals import SIGNALS, Interrupted

#: Exit status of an interrupted sweep, for SIGINT and SIGTERM alike (docs/studies.md).
EXIT_INTERRUPTED = 130
HOOK_ENV = "WPL_MBD_SWEEP_SIGNAL_AT"


class SweepInterrupted(Interrupted):
    """A SIGINT or SIGTERM ended the sweep; ``signal_name`` says which."""


class SweepSignals:
    """The record of SIGINT / SIGTERM for one sweep, and the pipe that wakes the driver."""

    def __init__(self) -> None:
        self.signal_name: str | None = None  # the first signal received
        self.received = 0
        self.handled = False  # the interrupt has been reported (or raised to the caller)
        self._deferring = 0
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)

    # -- the handler ------------------------------------------------------------------------
    def handler(self, signum: int, frame: object) -> None:
        self.received += 1
        if self.signal_name is None:
            self.signal_name = signal.Signals(signum).name
        try:
            os.write(self._w, b"\0")
        except OSError:  # the pipe is full: the driver has been woken already
            pass
        if not self._deferring:
            raise SweepInterrupted(self.signal_name)

    @property
    def requested(self) -> bool:
        return self.signal_name is not None

    def check(self) -> None:
        """Raise SweepInterrupted if a signal has been received (at any time, also one whose exception was lost)."""
        if self.signal_name is not None:
            raise SweepInterrupted(self.signal_name)

    @contextmanager
    def deferred(self, check: bool = True) -> Iterator[SweepSignals]:
        """Inside: a signal is only recorded (and wakes :meth:`fileno`'s readers); with ``check``,
        SweepInterrupted is raised at the end of the outermost block if one came."""
        self._deferring += 1
        try:
            yield self
        finally:
            self._deferring -= 1
        if check and not self._deferring:
            self.check()

    # -- waking the driver ------------------------------------------------------------------
    def fileno(self) -> int:
        """Readable once a signal has been received: for ``multiprocessing.connection.wait``."""
        return self._r

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` or until a signal arrives, whichever is first."""
        select.select([self._r], [], [], seconds)

    def close(self) -> None:
        for fd in (self._r, self._w):
            try:
                os.close(fd)
            except OSError:
                pass


_active: list[SweepSignals] = []


def active() -> SweepSignals | None:
    """The signals of the sweep running in this process, if any."""
    return _active[-1] if _active else None


@contextmanager
def sweep_signals() -> Iterator[SweepSignals]:
    """SIGINT and SIGTERM recorded by a :class:`SweepSignals` for the block (the main thread's
    handlers; the one already installed by an enclosing block is reused). Outside the main
    thread no handler can be installed: the record stays empty and the caller's handling applies."""
    current = active()
    if current is not None:
        yield current
        return
    sweep = SweepSignals()
    if threading.current_thread() is not threading.main_thread():
        yield sweep
        sweep.close()
        return
    sweep._deferring += 1  # installing and restoring the handlers is not interrupted halfway
    previous = {s: signal.signal(s, sweep.handler) for s in SIGNALS}
    _active.append(sweep)
    sweep._deferring -= 1
    try:
        yield sweep
    except KeyboardInterrupt:
        sweep.handled = True  # it goes to the caller
        raise
    finally:
        sweep._deferring += 1
        _active.remove(sweep)
        for s, h in previous.items():
            signal.signal(s, h)
        sweep.close()
    if sweep.requested and not sweep.handled:  # came after the block's last check
        raise SweepInterrupted(sweep.signal_name or "SIGINT")


@contextmanager
def children_immune() -> Iterator[None]:
    """SIGINT blocked in this thread while it starts child processes: the mask is inherited
    through fork and exec, so they (a forkserver, the case processes it forks, Dask's workers)
    are deaf to a terminal's Ctrl-C, which reaches the whole process group: the driver decides
    (else the forkserver died with a traceback when it came during its preload imports, and a
    case process in its start-up was recorded as crashed). A SIGINT meanwhile is not lost: it is
    delivered to this process when the block ends."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def interrupted_message(signal_name: str | None, where: str) -> str:
    """The one line an interrupted sweep prints: ``interrupted (SIGINT): <where>``."""
    return f"interrupted ({signal_name or 'SIGINT'}): {where}"


# -- the tests' hook ----------------------------------------------------------------------------
_reached: dict[str, int] = {}


def _hook() -> tuple[str, int, float, int, bool] | None:
    text = os.environ.get(HOOK_ENV)
    if not text:
        return None
    finalizer = "~finalizer" in text
    text = text.replace("~finalizer", "")
    text, _, name = text.partition("/")
    signum = signal.Signals[name if name.startswith("SIG") else "SIG" + name] if name else signal.SIGINT
    text, _, ms = text.partition("+")
    phase, _, nth = text.partition("@")
    return phase, int(nth or 1), float(ms or 0.0) / 1e3, int(signum), finalizer


def checkpoint(phase: str) -> None:
    """Tests only (``WPL_MBD_SWEEP_SIGNAL_AT``): send this process its signal at ``phase``."""
    hook = _hook()
    if hook is None or hook[0] != phase:
        return
    name, nth, delay_s, signum, finalizer = hook
    _reached[name] = _reached.get(name, 0) + 1
    if _reached[name] != nth:
        return
    print(f"wpl-mbd test hook: {signal.Signals(signum).name} at {phase}@{nth}", file=sys.stderr, flush=True)

    def send() -> None:
        os.kill(os.getpid(), signum)

    if delay_s > 0:
        threading.Timer(delay_s, send).start()
    elif finalizer:  # delivered while a multiprocessing Finalize callback runs (as gc runs them)
        from multiprocessing import util

        class Owner:
            pass

        owner = Owner()
        util.Finalize(owner, send)
        del owner  # the weakref callback runs now; the handler runs inside it
    else:
        send()
