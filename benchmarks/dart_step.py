"""Wall time per 1 kHz control step of DartSawyer (control law + one DART step).

Run: ``python benchmarks/dart_step.py [seconds_simulated]``. The hand tracks the paper
experiment's path at 0.03 m/s in tracking mode; the master-facing call is
``do_step(t, 0.001)`` (one control step per call) and ``do_step(t, 0.01)`` (ten per call).
"""

from __future__ import annotations

import math
import sys
import time

from wpl_mbd.components.dart_sawyer import DartSawyer


def bench(seconds: float, h: float) -> float:
    robot = DartSawyer("robot")
    robot.initialize(0.0)
    n = round(seconds / h)
    start = time.perf_counter()
    for k in range(n):
        t = k * h
        x = min(0.03 * t, 0.56)
        robot.set_inputs({"ref_pos_x_m": x, "ref_pos_y_m": 0.18 * math.sin(math.pi * x / 0.28) + 0.5,
                          "ref_pos_z_m": 0.0, "ref_vel_x_m_per_s": 0.03,
                          "ref_vel_y_m_per_s": 0.03 * 0.18 * math.pi / 0.28 * math.cos(math.pi * x / 0.28)})
        robot.do_step(t, h)
        robot.get_outputs()
    return (time.perf_counter() - start) / round(seconds / robot.period)


if __name__ == "__main__":
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    for h in (0.001, 0.01):
        per_step = bench(seconds, h)
        print(f"DartSawyer, communication step {h * 1e3:g} ms: {per_step * 1e6:.1f} us wall per 1 kHz "
              f"control step ({1e-3 / per_step:.1f}x real time)")
