"""Build the plain-Python system of a scenario (controller, ideal robot, spring human) and run it."""

from __future__ import annotations

from ..components.controller import ControllerBlock
from ..components.force_noise import ForceNoise
from ..components.ideal_robot import IdealRobot
from ..components.spring_human import SpringHuman
from ..config.scenario import Scenario
from ..cosim import Connection, Master, System
from ..learning import make_method
from .run import MethodRun, max_steps, run_master, sources_of

AXES = ("x", "y", "z")


def make_controller(
    scenario: Scenario, method_name: str, step_s: float, name: str = "controller", initial_waypoints=None
) -> ControllerBlock:
    """The controller block of ``scenario`` running ``method_name`` (W_0: the scenario's unless given)."""
    w0 = scenario.initial_waypoints() if initial_waypoints is None else initial_waypoints
    method = make_method(method_name, w0, scenario.learning_params())
    p = scenario.planner
    return ControllerBlock(
        method,
        scenario.scenario.iterations,
        p.speed_m_per_s,
        p.path_point_spacing_m,
        p.return_speed_m_per_s,
        step_s,
        scenario.simulation.iteration_timeout_s,
        p.replan_from,
        name=name,
        progress=p.progress,
        hand_spacing_m=p.hand_path_point_spacing_m,
    )


def build_system(
    scenario: Scenario, method_name: str, force_noise_sigma_N: float = 0.0, initial_waypoints=None
) -> tuple[System, ControllerBlock]:
    """Controller block + ideal robot + spring human (Eq. 3 with e = 0, Eq. 4).

    ``force_noise_sigma_N`` > 0 puts a seeded Gaussian force noise (seed: scenario.seed) between
    the human and the controller; ``initial_waypoints`` replaces the scenario's W_0.
    """
    controller = make_controller(scenario, method_name, scenario.simulation.step_s, initial_waypoints=initial_waypoints)
    robot = IdealRobot("robot")
    human = SpringHuman.on_path(
        scenario.path.geometry(), scenario.human.stiffness_N_per_m, scenario.human.target, "human"
    )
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


def run_method(scenario: Scenario, method_name: str, progress=None, recording=None, **build) -> MethodRun:
    """Run ``method_name`` on ``scenario``; errors are caught and kept with what was recorded.

    ``progress(n)`` is called after every step with the number of finished iterations;
    ``recording`` streams the record to a run folder (see ``run_master``).
    """
    system, controller = build_system(scenario, method_name, **build)
    master = Master(system, scenario.simulation.step_s)
    error = run_master(master, max_steps(scenario), controller, progress, recording=recording)
    forces = sources_of(system, [f"controller.force_{a}_N" for a in AXES])
    return MethodRun(method_name, master.recorder, controller.records, master.steps, error, forces)
