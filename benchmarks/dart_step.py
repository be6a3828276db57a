"""Wall time per 1 kHz control step of DartSawyer (control law + one DART step).

Run: ``python benchmarks/dart_step.py [seconds_simulated]``. The hand tracks the paper
experiment's path at 0.03 m/s in tracking mode; the master-facing call is
``do_step(t, 0.001)`` (one control step per call) and ``do_step(t, 0.01)`` (ten per call),
with the ideal plant and with the ``real`` plant preset (the law on its own model skeleton,
friction, delay and noise).
Then the floor: the DART calls of one control step alone (``World.step`` and the state and
dynamics queries the law makes), without the law's arithmetic or the protocol; and the split of
the component's CPU time per control step as the master drives it (``bench_split``).
"""

from __future__ import annotations

import math
import sys
import time

import dartpy as dart
import numpy as np

from wpl_mbd.components.dart_sawyer import DartSawyer
from wpl_mbd.components.impedance_kernel import impedance_torque
from wpl_mbd.components.sawyer_model import DEFAULT_URDF, load_skeleton


def bench(seconds: float, h: float, plant: str = "ideal") -> float:
    robot = DartSawyer("robot", plant=plant)
    robot.initialize(0.0)
    robot.set_inputs({"ref_pos_x_m": 0.0, "ref_pos_y_m": 0.5, "ref_pos_z_m": 0.0})
    robot.do_step(0.0, h)  # a warm-up step before the clock starts (initialize already loaded the compiled law)
    robot.initialize(0.0)
    n = round(seconds / h)
    start = time.perf_counter()
    for k in range(n):
        t = k * h
        x = min(0.03 * t, 0.56)
        robot.set_inputs(
            {
                "ref_pos_x_m": x,
                "ref_pos_y_m": 0.18 * math.sin(math.pi * x / 0.28) + 0.5,
                "ref_pos_z_m": 0.0,
                "ref_vel_x_m_per_s": 0.03,
                "ref_vel_y_m_per_s": 0.03 * 0.18 * math.pi / 0.28 * math.cos(math.pi * x / 0.28),
            }
        )
        robot.do_step(t, h)
        robot.get_outputs()
    return (time.perf_counter() - start) / round(seconds / robot.period)


def bench_dart_alone(seconds: float, timer=time.perf_counter, ext_force: bool = False) -> float:
    """World.step plus the queries of one control step, the arm held near its start pose.

    The torques are those of a joint PD about the start pose (scaled by M, plus c + g), with a small wobble,
    computed in an untimed first pass; the timed pass replays them from the same start (DART is
    deterministic, so the arm moves as in the first pass: held, away from its joint limits, whose
    constraint solving would otherwise be timed too). ``timer``: the clock (``time.process_time``
    for CPU time); ``ext_force``: also the ``setExtForce`` of a human force at the hand (as in a
    co-simulation with a human)."""
    robot = DartSawyer("robot")
    world = dart.simulation.World()
    world.setTimeStep(robot.period)
    world.setGravity(np.array([0.0, 0.0, -9.81]))
    skel = load_skeleton(DEFAULT_URDF)
    world.addSkeleton(skel)
    world.getConstraintSolver().getCollisionGroup().removeShapeFramesOf(skel)  # as the component's world
    hand, frame = skel.getBodyNode("right_hand"), dart.dynamics.Frame.World()
    n = round(seconds / robot.period)
    wobble = np.sin(np.arange(n) * robot.period * 2 * math.pi)[:, None] * np.full(7, 0.5)  # rad/s2
    force, zero3 = np.array([0.1, 1.0, 0.0]), np.zeros(3)
    q0 = np.array(robot.q_start)

    def restart():
        skel.setPositions(q0)
        skel.setVelocities(np.zeros(7))
        world.reset()  # time 0, same state: the replay is the first pass again

    restart()
    torques = np.empty((n, 7))
    drift = 0.0
    for k in range(n):  # untimed: the holding torques
        q, dq = skel.getPositions(), skel.getVelocities()
        drift = max(drift, float(np.max(np.abs(q - q0))))
        x = 158.0 * (q0 - q) - 25.1 * dq + wobble[k]  # (2 pi 2 Hz)^2, 2 x 2 pi 2 Hz: critically damped at 2 Hz
        torques[k] = skel.getMassMatrix().dot(x) + skel.getCoriolisAndGravityForces()
        if ext_force:  # held against the hand's force too
            torques[k] -= np.asarray(hand.getLinearJacobian(frame)).T.dot(force)
        skel.setForces(torques[k])
        if ext_force:
            hand.setExtForce(force, zero3, False, True)
        world.step()
    end = np.array(skel.getPositions())
    if drift > 0.05:
        raise RuntimeError(f"the holding torques let the arm drift {drift:.3f} rad from its start pose")
    restart()
    start = timer()
    for k in range(n):
        skel.getPositions(), skel.getVelocities(), hand.getJacobian(frame), hand.getTransform().matrix()
        skel.getMassMatrix(), hand.getJacobianClassicDeriv(frame), skel.getCoriolisAndGravityForces()
        skel.setForces(torques[k])
        if ext_force:
            hand.setExtForce(force, zero3, False, True)
        world.step()
    per_step = (timer() - start) / n
    if not np.array_equal(skel.getPositions(), end):  # outside the clock: the replay was the first pass
        raise RuntimeError("the timed pass did not replay the first pass")
    return per_step


def bench_exchange(seconds: float, timer=time.process_time) -> float:
    """CPU time per 1 kHz step as the multi-rate master drives the component: the external force
    set every step and the reference every 10th (by position, ``array_exchange``), one
    ``do_step(t, 0.001)`` and ``output_values()``."""
    robot = DartSawyer("robot")
    robot.initialize(0.0)
    set_ref = robot.input_setter([f"ref_pos_{a}_m" for a in "xyz"] + [f"ref_vel_{a}_m_per_s" for a in "xyz"])
    set_force = robot.input_setter([f"ext_force_{a}_N" for a in "xyz"])
    n = round(seconds / robot.period)
    start = timer()
    for k in range(n):
        t = k * robot.period
        if k % 10 == 0:
            x = min(0.03 * t, 0.56)
            set_ref([x, 0.18 * math.sin(math.pi * x / 0.28) + 0.5, 0.0, 0.03, 0.0, 0.0])
        set_force([0.1, 1.0 + 0.5 * math.sin(t), 0.0])
        robot.do_step(t, robot.period)
        robot.output_values()
    per_step = (timer() - start) / n
    robot.terminate()
    return per_step


def bench_split(seconds: float, repeats: int = 3) -> None:
    """Print the component's CPU time per control step beside DART's own calls, and the parts of
    the difference that can be timed alone: the compiled law (``impedance_kernel.impedance_torque`` at a
    fixed state, its three DART queries computed once) and the stderr capture around DART (``dart_log``)."""
    from timeit import repeat

    clock = time.process_time
    component = min(bench_exchange(seconds) for _ in range(repeats))
    dart_alone = min(bench_dart_alone(seconds, clock, ext_force=True) for _ in range(repeats))
    robot = DartSawyer("robot")
    robot.initialize(0.0)
    robot.set_inputs({"ref_pos_x_m": 0.01, "ref_pos_y_m": 0.5, "ref_pos_z_m": 0.0, "ext_force_y_N": 1.0})
    for _ in range(20):
        robot.do_step(robot.t, robot.period)
    state, gains = robot._state, robot._kernel_gains
    mass_matrix, jacobian_deriv, coriolis_gravity = robot._kernel_queries
    queries = (mass_matrix(), jacobian_deriv(robot._frame), coriolis_gravity())  # computed once, outside the timing
    names = {
        "robot": robot,
        "kernel": impedance_torque,
        "state": state,
        "queries": queries,
        "held": robot._kernel_held,
        "gain": robot._pose_gain,
        "gains": gains,
        "limits": robot.effort_limits,
        "max_abs": np.zeros(7),
    }

    def cost(statement: str, number: int = 20000) -> float:
        return min(repeat(statement, globals=names, number=number, repeat=5, timer=clock)) / number

    law = cost("kernel(*state, *queries, held, gain, gains, limits, max_abs)")
    capture = cost("with robot.dart_warnings: pass")
    robot.terminate()
    print(
        f"split per 1 kHz control step (CPU, best of {repeats}): component {component * 1e6:.1f} us "
        f"(setters, do_step, output_values), DART's own calls {dart_alone * 1e6:.1f} us "
        f"({component / dart_alone:.2f}x, aim <= 1.5x); of the difference {(component - dart_alone) * 1e6:.1f} us, "
        f"timed alone (warm caches: lower bounds of their cost in the loop): the compiled law's call {law * 1e6:.1f} us, the stderr capture {capture * 1e6:.1f} us, "
        f"the rest (protocol, checks, cache misses) {(component - dart_alone - law - capture) * 1e6:.1f} us"
    )


if __name__ == "__main__":
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    for plant in ("ideal", "real"):
        for h in (0.001, 0.01):
            per_step = bench(seconds, h, plant)
            print(
                f"DartSawyer ({plant} plant), communication step {h * 1e3:g} ms: {per_step * 1e6:.1f} us wall "
                f"per 1 kHz control step ({1e-3 / per_step:.1f}x real time)"
            )
    per_step = bench_dart_alone(seconds)
    print(f"DART calls alone (World.step + the law's queries): {per_step * 1e6:.1f} us wall per control step")
    bench_split(min(seconds, 3.0))
