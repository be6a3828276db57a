"""Each delay of the interaction loop placed where it acts, with its own loop and margin.

Per axis, with the robot impedance R(s) = H_e s^2 + K_v s + K_p, the human Z_h = Zn/Zd
(:meth:`HumanArm.impedance`) and the sensor S = nS/dS (Pade of its nominal delay, in the loop
only in tracking mode or with ``compliant_uses_measured_force``), an extra pure delay e^{-sT} at one
place turns the characteristic equation into ``P(s) + Q(s) e^{-sT} = 0``, i.e. the loop
``L_loc = Q / P`` closed through the delay. Locations:

``human_force``
    the human's force on the robot (the spring-damper force of the human model, its inertia
    too for a rigid grip) arrives T late, at the robot and at the wrist sensor alike:
    L = Y Z_h (compliant), Y Z_h (1 - S) (tracking): the mode loop of :mod:`.margins`.
``human_spring_damper_force``
    rigid grip with a hand mass only: the arm's spring-damper force d_h s + k_h acts T late while the
    hand mass m_h moves with the robot: P = R + m_h s^2 (+ the measured-force terms), Q = (d_h s + k_h).
``robot_impedance_force``
    the robot's impedance force K_p e + K_v e' acts T late (control computation / bus):
    P = H_e s^2 + Z_h [+ Z_h (1 - S)... in tracking], Q = K_v s + K_p.
``measured_force``
    tracking mode (or compliant with the measured force): the F/T reading that the robot
    cancels is T later than the sensor's nominal delay: P = R + Z_h, Q = -Z_h S.
``human_reaction``
    contact model only (msd human FMUs, progression_mode = 1, along the path direction): the
    arm spring-damper A = d_h s + k_h pulls the hand towards the robot position the human
    perceived T earlier (``reaction_delay_s`` of msd_human_delayed): with M = m_h s^2 and the
    contact C, P = (M + A + C)(R + C) - C^2, Q = -C A.

Every polynomial is highest power first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from .margins import ForceSensor, HumanArm, Margins, RobotImpedance, _poly, _tf, loop_margins, sensor_transfer

LOCATIONS = ("human_force", "human_spring_damper_force", "robot_impedance_force", "measured_force", "human_reaction")

WHERE = {
    "human_force": "on the human's force on the robot (spring-damper force of the human model; with a rigid "
    "grip its inertia too), F_h(t - T)",
    "human_spring_damper_force": "rigid grip: on the arm's spring-damper force d_h X' + k_h X only, the hand's "
    "inertia moving with the robot (neuromuscular delay)",
    "robot_impedance_force": "on the robot's impedance force K_p e + K_v e' (control computation or bus delay)",
    "measured_force": "on the measured force the robot cancels (F/T reading later than its nominal delay)",
    "human_reaction": "on the robot position the human perceives (arm spring-damper towards X(t - T); "
    "msd_human_delayed reaction_delay_s, along the path direction in follow mode)",
}


@dataclass(frozen=True)
class DelayLoop:
    """One delay location: ``P + Q e^{-sT} = 0``; ``loop = Q / P``."""

    location: str
    where: str
    P: np.ndarray
    Q: np.ndarray

    @property
    def loop(self) -> ct.TransferFunction:
        return _tf(self.Q, self.P)

    def margins(self, nyquist_rad_s: float = math.inf) -> Margins:
        return loop_margins(self.loop, nyquist_rad_s)


def _R(robot: RobotImpedance) -> np.ndarray:
    return np.array([robot.mass_kg, robot.damping_Ns_per_m, robot.stiffness_N_per_m], dtype=float)


def delay_loops(
    mode: str, robot: RobotImpedance, human: HumanArm, sensor: ForceSensor, compliant_uses_measured_force: bool = False
) -> dict[str, DelayLoop]:
    """The delay locations that act in ``mode`` (see the module docstring), by name."""
    pm, pa = np.polymul, np.polyadd
    R = _R(robot)
    Zn, Zd = human.impedance()
    sensed = mode == "tracking" or compliant_uses_measured_force
    nS, dS = _poly(sensor_transfer(sensor)) if sensed else (np.array([0.0]), np.array([1.0]))
    out: dict[str, DelayLoop] = {}
    # the force the robot feels from the human, per unit X, with the measured-force path:
    # tracking: Z_h (1 - S); compliant with measured force (admittance): Z_h S; else Z_h
    if mode == "tracking":
        Fn, Fd = pm(Zn, np.polysub(dS, nS)), pm(Zd, dS)
    elif compliant_uses_measured_force:
        Fn, Fd = pm(Zn, nS), pm(Zd, dS)
    else:
        Fn, Fd = Zn, Zd
    out["human_force"] = DelayLoop("human_force", WHERE["human_force"], pm(R, Fd), Fn)
    if human.rigid and human.mass_kg > 0 and not sensed:
        Ms2 = np.array([human.mass_kg, 0.0, 0.0])
        out["human_spring_damper_force"] = DelayLoop(
            "human_spring_damper_force",
            WHERE["human_spring_damper_force"],
            pa(R, Ms2),
            np.array([human.damping_Ns_per_m, human.stiffness_N_per_m]),
        )
    Hs2 = np.array([robot.mass_kg, 0.0, 0.0])
    out["robot_impedance_force"] = DelayLoop(
        "robot_impedance_force",
        WHERE["robot_impedance_force"],
        pa(pm(Hs2, Fd), Fn),
        pm(np.array([robot.damping_Ns_per_m, robot.stiffness_N_per_m]), Fd),
    )
    if sensed:
        if mode == "tracking":  # (R + Z_h) - Z_h S e^{-sT} = 0
            out["measured_force"] = DelayLoop(
                "measured_force", WHERE["measured_force"], pm(pa(pm(R, Zd), Zn), dS), -pm(Zn, nS)
            )
        else:  # admittance: R X = Z_h S e^{-sT} X... the robot moves with the measured force
            out["measured_force"] = DelayLoop("measured_force", WHERE["measured_force"], pm(pm(R, Zd), dS), pm(Zn, nS))
    if not human.rigid:
        M = np.array([human.mass_kg, 0.0, 0.0])
        A = np.array([human.damping_Ns_per_m, human.stiffness_N_per_m])
        C = np.array([human.contact_damping_Ns_per_m, human.contact_stiffness_N_per_m])
        # the robot side of the contact: R (+ the measured-force term in tracking, with S folded in)
        if mode == "tracking":  # robot: R X = F_c - S F_c  ->  (R / (1 - S)) X = F_c
            Rn, Rd = pm(R, dS), np.polysub(dS, nS)
        else:
            Rn, Rd = R, np.array([1.0])
        MAC = pa(pa(M, A), C)
        # (M + A + C)(R + C) - C^2 with R = Rn/Rd, times Rd
        P: np.ndarray = np.polysub(pm(MAC, pa(Rn, pm(C, Rd))), pm(pm(C, C), Rd))
        out["human_reaction"] = DelayLoop("human_reaction", WHERE["human_reaction"], P, -pm(pm(C, A), Rd))
    return out


def location_margins(
    mode: str,
    robot: RobotImpedance,
    human: HumanArm,
    sensor: ForceSensor,
    compliant_uses_measured_force: bool = False,
    control_rate_Hz: float = 1000.0,
) -> dict:
    """Margins per delay location, with the Nyquist frequency of the sampled signal in each loop
    (the sensor's for a loop through the measured force, else the control rate's)."""
    sensed = mode == "tracking" or compliant_uses_measured_force
    ny_sensor = math.pi * float(sensor.rate_Hz) if math.isfinite(float(sensor.rate_Hz)) else math.inf
    ny_control = math.pi * float(control_rate_Hz)
    out = {}
    for name, dl in delay_loops(mode, robot, human, sensor, compliant_uses_measured_force).items():
        ny = ny_sensor if (sensed and name != "human_reaction") else ny_control
        m = dl.margins(ny)
        out[name] = {"where": dl.where, "margins": m, "P": dl.P, "Q": dl.Q}
    return out
