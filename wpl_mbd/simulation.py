"""Build the plain-Python system of a scenario for one method and run it."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .components.controller import ControllerBlock, IterationRecord
from .components.force_noise import ForceNoise
from .components.ideal_robot import IdealRobot
from .components.spring_human import SpringHuman
from .config.scenario import Scenario
from .cosim import Connection, Master, System
from .cosim.recorder import Recorder
from .learning import make_method

AXES = ("x", "y", "z")


def make_controller(scenario: Scenario, method_name: str, step_s: float, name: str = "controller",
                    initial_waypoints=None) -> ControllerBlock:
    """The controller block of ``scenario`` running ``method_name`` (W_0: the scenario's unless given)."""
    w0 = scenario.initial_waypoints() if initial_waypoints is None else initial_waypoints
    method = make_method(method_name, w0, scenario.learning_params())
    p = scenario.planner
    return ControllerBlock(method, scenario.scenario.iterations, p.speed_m_per_s, p.path_point_spacing_m,
                           p.return_speed_m_per_s, step_s, scenario.simulation.iteration_timeout_s, p.replan_from,
                           name=name)


def build_system(scenario: Scenario, method_name: str, force_noise_sigma_N: float = 0.0,
                 initial_waypoints=None) -> tuple[System, ControllerBlock]:
    """Controller block + ideal robot + spring human (Eq. 3 with e = 0, Eq. 4).

    ``force_noise_sigma_N`` > 0 puts a seeded Gaussian force noise (seed: scenario.seed) between
    the human and the controller; ``initial_waypoints`` replaces the scenario's W_0.
    """
    controller = make_controller(scenario, method_name, scenario.simulation.step_s, initial_waypoints=initial_waypoints)
    robot = IdealRobot("robot")
    human = SpringHuman(scenario.path.geometry(), scenario.human.stiffness_N_per_m, scenario.human.target, "human")
    conns = [Connection(f"controller.ref_pos_{a}_m", f"robot.ref_pos_{a}_m") for a in AXES]
    conns += [Connection(f"controller.ref_vel_{a}_m_per_s", f"robot.ref_vel_{a}_m_per_s") for a in AXES]
    conns += [Connection(f"robot.pos_{a}_m", f"human.pos_{a}_m") for a in AXES]
    conns += [Connection(f"robot.pos_{a}_m", f"controller.pos_{a}_m") for a in AXES]
    components = [controller, robot, human]
    if force_noise_sigma_N > 0:
        components.append(ForceNoise(force_noise_sigma_N, scenario.scenario.seed, "sensor"))
        conns += [Connection(f"human.force_{a}_N", f"sensor.force_{a}_N") for a in AXES]
        conns += [Connection(f"sensor.measured_force_{a}_N", f"controller.force_{a}_N") for a in AXES]
    else:
        conns += [Connection(f"human.force_{a}_N", f"controller.force_{a}_N") for a in AXES]
    return System(components, conns), controller


@dataclass
class MethodRun:
    """What one method's run produced; kept even when the run failed half-way."""

    method: str
    recorder: Recorder
    records: list[IterationRecord]
    steps: int
    error: str | None = None
    force_columns: tuple[str, ...] = ()  # recorded signals feeding the controller's force inputs
    position_columns: tuple[str, ...] = ("robot.pos_x_m", "robot.pos_y_m", "robot.pos_z_m")


def sources_of(system: System, inputs: list[str]) -> tuple[str, ...]:
    """The output feeding each of ``inputs`` ("component.port")."""
    feeds = {c.dst: c.src for c in system.connections}
    return tuple(feeds[i] for i in inputs)


def max_steps(scenario: Scenario) -> int:
    """An upper bound on the steps of a run (iteration timeout plus the return, per iteration)."""
    sim = scenario.simulation
    per_iter = sim.iteration_timeout_s / sim.step_s + 10 * (1 + 1 / (scenario.planner.return_speed_m_per_s * sim.step_s))
    return int(math.ceil(scenario.scenario.iterations * per_iter)) + 10


def run_master(master: Master, steps: int, controller: ControllerBlock | None = None, progress=None,
               finish: bool = False) -> str | None:
    """Initialise and run ``master`` for at most ``steps``; the error text, or None.

    Any failure, an interrupt included, ends the run with its record kept. A controller that has
    not done its iterations when the steps run out is an error too. ``finish`` records the point
    after the last step (fixed-time runs).
    """
    tick = (lambda m: progress(len(controller.records))) if (progress and controller is not None) else None
    error = None
    try:
        master.initialize(0.0)
        master.run(steps, progress=tick)
        if finish:
            master.finish()
    except BaseException as exc:  # keep the partial record; the caller reports the error
        error = "interrupted (KeyboardInterrupt)" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
    finally:
        try:
            master.terminate()
        except Exception as exc:  # a failing terminate must not hide the run's own error
            error = error or f"terminate failed: {type(exc).__name__}: {exc}"
    if error is None and controller is not None and len(controller.records) < controller.iterations:
        error = (f"the run stopped at its step limit ({steps} steps) after {len(controller.records)} of "
                 f"{controller.iterations} iterations")
    return error


def run_method(scenario: Scenario, method_name: str, progress=None, **build) -> MethodRun:
    """Run ``method_name`` on ``scenario``; errors are caught and kept with what was recorded.

    ``progress(n)`` is called after every step with the number of finished iterations.
    """
    system, controller = build_system(scenario, method_name, **build)
    master = Master(system, scenario.simulation.step_s)
    error = run_master(master, max_steps(scenario), controller, progress)
    forces = sources_of(system, [f"controller.force_{a}_N" for a in AXES])
    return MethodRun(method_name, master.recorder, controller.records, master.steps, error, forces)
