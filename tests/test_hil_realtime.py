"""The real-time master's scheduling: ``realtime_priority`` puts the loop thread at SCHED_FIFO
for the run only; a thread started from the loop meanwhile begins at the normal policy
(SCHED_RESET_ON_FORK); the old policy is back after the run, also when a component fails.
Needs the right to set real-time priorities (root or CAP_SYS_NICE); skipped without it."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.cosim import System
from wpl_mbd.errors import ComponentError
from wpl_mbd.hil.realtime import SWITCH_INTERVAL_S, RealtimeMaster


class Constant(Component):
    description = ComponentDescription(kind="constant", inputs=(), outputs=(Port("x_m", "m"),), feedthrough=frozenset())

    def __init__(self, name, fail_at_step=None):
        super().__init__(name)
        self.fail_at_step, self.steps = fail_at_step, 0

    def initialize(self, t0):
        pass

    def set_inputs(self, values):
        pass

    def get_outputs(self):
        return {"x_m": 1.0}

    def do_step(self, t, h):
        self.steps += 1
        if self.steps == self.fail_at_step:
            raise RuntimeError("device gone")


def _policy() -> tuple[int, int]:
    return os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK, os.sched_getparam(0).sched_priority


def _started_thread_policy() -> tuple[int, int]:
    seen = []
    t = threading.Thread(target=lambda: seen.append(_policy()))
    t.start()
    t.join()
    return seen[0]


@pytest.mark.parametrize("fail_at_step", [None, 3], ids=["finishes", "component fails"])
def test_loop_at_fifo_for_the_run_only_and_threads_it_starts_are_normal(fail_at_step):
    before, interval = _policy(), sys.getswitchinterval()
    master = RealtimeMaster(System([Constant("c", fail_at_step)], []), 0.01, realtime_priority=7)
    seen = []

    def progress(m):
        seen.append((_policy(), _started_thread_policy(), sys.getswitchinterval()))

    master.initialize(0.0)
    try:
        master.run_realtime(5, progress=progress)
    except ComponentError as exc:  # named: component, time, call
        assert fail_at_step is not None
        assert str(exc).startswith("component 'c'") and "do_step failed: RuntimeError: device gone" in str(exc)
    finally:
        master.terminate()
    if master.priority_applied.startswith("not applied"):
        pytest.skip(f"no right to set SCHED_FIFO here: {master.priority_applied}")
    assert len(seen) == (5 if fail_at_step is None else fail_at_step - 1)
    assert all(s[:2] == ((os.SCHED_FIFO, 7), before) for s in seen)  # the started threads: as before the run
    assert all(s[2] == pytest.approx(SWITCH_INTERVAL_S, rel=1e-6) for s in seen)
    assert _policy() == before and sys.getswitchinterval() == interval
