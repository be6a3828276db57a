"""The FT300 simulator in a process of its own, for dry runs: its 100 Hz stream and Modbus answers
do not share the real-time loop's interpreter (GIL), so the loop's deadlines and the frames'
age measure the loop and the link, as on the bench, not the simulator's thread.

Same use as :class:`~wpl_mbd.hil.ft300_sim.Ft300Simulator` for the FT300 component (``path``,
``start``, ``set_force``, ``stop``); the force it streams is shared memory the child reads at
every frame. The child ends when told to, and on its own when its parent is gone.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import tempfile
from pathlib import Path

from ..errors import ComponentError
from .ft300_sim import Ft300Simulator, counts_of


class _SharedForceSimulator(Ft300Simulator):
    """Reads the counts of every frame from shared memory (written by the parent)."""

    def __init__(self, shared, **kwargs) -> None:
        super().__init__(**kwargs)
        self._shared = shared

    def _emit(self) -> None:
        with self._lock:
            self._counts = list(self._shared[:])
        super()._emit()


def _serve(path: str, rate_Hz: float, seed: int, shared, ready, stop, parent: int) -> None:
    sim = _SharedForceSimulator(shared, link=path, rate_Hz=rate_Hz, seed=seed)
    sim.start()
    ready.set()
    try:
        while not stop.wait(0.2):
            if os.getppid() != parent:  # the parent died (e.g. SIGKILL): nothing reads the port any more
                break
    finally:
        sim.stop()


class Ft300SimulatorProcess:
    def __init__(self, rate_Hz: float = 100.0, seed: int = 0) -> None:
        self._dir = tempfile.mkdtemp(prefix="ft300-sim-")
        self.path = str(Path(self._dir) / "ft300")
        self.rate_Hz, self.seed = float(rate_Hz), int(seed)
        ctx = mp.get_context("spawn")
        self._shared = ctx.Array("i", 6)
        self._ready, self._stop = ctx.Event(), ctx.Event()
        self._proc = ctx.Process(
            target=_serve,
            name="ft300-sim",
            daemon=True,
            args=(self.path, self.rate_Hz, self.seed, self._shared, self._ready, self._stop, os.getpid()),
        )

    def start(self, timeout_s: float = 30.0) -> str:
        """Start the child and wait until the device is plugged in; returns the device path."""
        self._proc.start()
        if not self._ready.wait(timeout_s):
            self.stop()
            raise ComponentError("ft300-sim", None, f"the FT300 simulator process did not start within {timeout_s:g} s")
        return self.path

    def set_force(self, force_N, moment_N_m=(0.0, 0.0, 0.0)) -> None:
        self._shared[:] = counts_of(force_N, moment_N_m)

    def stop(self) -> None:
        self._stop.set()
        if self._proc.pid is not None:
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=5.0)
        shutil.rmtree(self._dir, ignore_errors=True)
