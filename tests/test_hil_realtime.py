"""The real-time master's scheduling: ``realtime_priority`` puts the loop thread at SCHED_FIFO P
and the process's other threads (device readers, roslibpy's) at P - 1 for the run, and gives
every thread its old policy back afterwards. Needs the right to set real-time priorities
(root or CAP_SYS_NICE); skipped without it."""

from __future__ import annotations

import os
import threading

import pytest

from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.cosim import System
from wpl_mbd.hil.realtime import RealtimeMaster


class Constant(Component):
    description = ComponentDescription(kind="constant", inputs=(), outputs=(Port("x_m", "m"),),
                                       feedthrough=frozenset())

    def initialize(self, t0):
        pass

    def set_inputs(self, values):
        pass

    def get_outputs(self):
        return {"x_m": 1.0}

    def do_step(self, t, h):
        pass


def _policy(tid: int) -> tuple[int, int]:
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority


def test_loop_at_p_other_threads_at_p_minus_one_then_restored():
    stop = threading.Event()
    reader = threading.Thread(target=stop.wait, name="device-reader", daemon=True)
    reader.start()
    before = {"loop": _policy(0), "reader": _policy(reader.native_id)}
    master = RealtimeMaster(System([Constant("c")], []), 0.01, realtime_priority=7)
    seen = []
    try:
        master.initialize(0.0)
        master.run_realtime(5, progress=lambda m: seen.append((_policy(0), _policy(reader.native_id))))
    finally:
        master.terminate()
        stop.set()
    if master.priority_applied.startswith("not applied"):
        pytest.skip(f"no right to set SCHED_FIFO here: {master.priority_applied}")
    assert seen and all(s == ((os.SCHED_FIFO, 7), (os.SCHED_FIFO, 6)) for s in seen)
    assert master.timing.priority.startswith("SCHED_FIFO 7, ") and "other threads at 6" in master.timing.priority
    assert {"loop": _policy(0), "reader": _policy(reader.native_id)} == before
