"""The FT 300 as a system-file component (``kind = "hil"``, ``model = "ft300"``).

Ports as the sensor FMU's (``fmus/ft_sensor``): inputs ``force_{x,y,z}_N``, outputs
``measured_force_{x,y,z}_N``; so the swap is the slot's kind and model. The inputs reach the
real sensor nowhere (a person presses the handle); in a dry run they are the force the
simulator streams, byte for byte through the driver. Extra outputs: the moments, the latest
frame's age (``frame_age_s``, for the stale check) and the counters.

Outputs are the latest frame the reader thread parsed (no interpolation, tare removed).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

from ..components.protocol import Component, ComponentDescription, Port
from ..errors import ComponentError, ConfigError
from .parameters import checked_parameters
from .safety import ISO_TS_15066_HAND_QUASI_STATIC_N

if TYPE_CHECKING:
    from .ft300 import Ft300

SLAVE_ID, RATE_HZ = 9, 100.0  # the FT 300's Modbus id and stream rate (ft300_protocol)

AXES = ("x", "y", "z")

#: name: (unit, default, description); ``port`` is a string, the rest numbers or booleans
PARAMETERS: dict[str, tuple] = {
    "port": ("1", "/dev/ttyUSB0", "serial device of the RS-485 adapter"),
    "slave_id": ("1", float(SLAVE_ID), "Modbus slave id (the FT 300's is 9)"),
    "tare_on_start": ("1", True, "zero the readings on the first frames (handle unloaded)"),
    "max_force_N": (
        "N",
        ISO_TS_15066_HAND_QUASI_STATIC_N,
        "safe stop above this interaction force (ISO/TS 15066 hand, quasi-static)",
    ),
    "sample_rate_Hz": ("Hz", RATE_HZ, "stream rate"),
    "stale_after_s": ("s", 2.0 / RATE_HZ, "safe stop when the latest frame is older (default two periods)"),
}

DESCRIPTION = ComponentDescription(
    kind="hil_ft300",
    inputs=tuple(Port(f"force_{a}_N", "N", f"dry run only: the force {a} the simulator streams", 0.0) for a in AXES),
    outputs=tuple(Port(f"measured_force_{a}_N", "N", f"measured force {a}") for a in AXES)
    + tuple(Port(f"measured_moment_{a}_N_m", "N.m", f"measured moment {a}") for a in AXES)
    + (
        Port("frame_age_s", "s", "age of the latest frame when read"),
        Port("bad_crc_frames", "1", "frames dropped for a wrong CRC"),
        Port("frame_rate_Hz", "Hz", "measured stream rate"),
    ),
    # stale_after_s has no start: its default follows sample_rate_Hz (two periods)
    parameters=tuple(
        Port(k, v[0], v[2], v[1] if isinstance(v[1], float) and k != "stale_after_s" else None)
        for k, v in PARAMETERS.items()
    ),
    feedthrough=frozenset(),
    description="Robotiq FT 300 over RS-485 (Modbus RTU + 100 Hz stream)",
)


def validate_parameters(given: Mapping[str, object], file: str, where: str) -> dict:
    numbers = [k for k, v in PARAMETERS.items() if isinstance(v[1], float)]
    out = checked_parameters(
        given,
        {k: v[1] for k, v in PARAMETERS.items()},
        {k: v[0] for k, v in PARAMETERS.items()},
        {k: (0.0, None, True) for k in numbers},
        file,
        where,
    )  # every number > 0
    if out["max_force_N"] > ISO_TS_15066_HAND_QUASI_STATIC_N:
        raise ConfigError(
            file,
            f"{where}.max_force_N",
            out["max_force_N"],
            f"must be in (0, {ISO_TS_15066_HAND_QUASI_STATIC_N:g}] N: a safe stop above the "
            f"permissible quasi-static contact force for the hand of ISO/TS 15066 (Table A.2) "
            f"would let the robot press a hand harder than the standard permits",
        )
    if "stale_after_s" not in given:
        out["stale_after_s"] = 2.0 / float(out["sample_rate_Hz"])
    if out["slave_id"] != int(out["slave_id"]) or not 1 <= out["slave_id"] <= 247:
        raise ConfigError(file, f"{where}.slave_id", out["slave_id"], "must be an integer Modbus id in [1, 247]")
    return out


class Ft300Component(Component):
    description = DESCRIPTION

    def __init__(self, name: str, parameters: dict, simulator=None) -> None:
        super().__init__(name)
        self.parameters = parameters
        self.simulator = simulator  # dry run: the Ft300Simulator the inputs drive
        self.period_s = 1.0 / float(parameters["sample_rate_Hz"])
        self.max_force_N = float(parameters["max_force_N"])
        self.stale_after_s = float(parameters["stale_after_s"])
        self.driver: Ft300 | None = None  # the Ft300 driver once connected
        # lockstep dry run: each exchange asks for one frame and waits for it; the frame carries the
        # force of the previous point (do_step keeps it), as a sensor one sample late (the FMU's delay)
        self.lockstep = bool(getattr(simulator, "lockstep", False))
        self._force: list[float] = [0.0, 0.0, 0.0]  # the latest input
        self._force_of_step: list[float] = [0.0, 0.0, 0.0]  # the input at the last do_step: the next frame's
        self._frames_asked = 0

    @property
    def port(self) -> str:
        return self.simulator.path if self.simulator is not None else str(self.parameters["port"])

    def connect(self) -> None:
        """Open the device (pre-flight): identify, stream, first frame, tare."""
        if self.driver is not None:
            return
        from .ft300 import Ft300

        self.driver = Ft300(self.port, slave=int(self.parameters["slave_id"])).open()
        if self.lockstep:  # the first frame (the simulator sends none of its own), now that the reader reads
            self._ask_frame([0.0, 0.0, 0.0])
        self.driver.wait_frame()
        if self.parameters["tare_on_start"]:
            time.sleep(2 * self.period_s)
            self.driver.tare()

    def initialize(self, t0: float) -> None:
        self.connect()

    def set_inputs(self, values: Mapping[str, float]) -> None:
        if self.simulator is not None and values:
            f = [values.get(f"force_{a}_N") for a in AXES]
            if None in f:
                return
            if self.lockstep:
                self._force = [float(v) for v in f if v is not None]
            else:
                self.simulator.set_force(f)

    def _ask_frame(self, force_N: list[float]) -> None:
        assert self.simulator is not None  # lockstep is a dry run's
        self.simulator.request_frame(force_N)
        self._frames_asked += 1

    #: seconds a lockstep exchange waits for the frame it asked for (the simulator's period, many times over)
    LOCKSTEP_WAIT_S = 30.0

    def _wait_frame_asked(self, d) -> None:
        end = time.monotonic() + self.LOCKSTEP_WAIT_S
        while d.parser.good_frames < self._frames_asked:
            if time.monotonic() > end:
                raise ComponentError(
                    self.name,
                    None,
                    f"lockstep: the frame asked for did not come within {self.LOCKSTEP_WAIT_S:g} s "
                    f"({d.parser.good_frames} of {self._frames_asked} frames)",
                )
            time.sleep(0.0002)

    def get_outputs(self) -> dict[str, float]:
        d = self.driver
        assert d is not None  # connected by initialize
        if self.lockstep:  # asked for here, so that the frame is fresh when the point's checks read its age
            self._ask_frame(self._force_of_step)
            self._wait_frame_asked(d)
        s = d.latest()
        now = time.monotonic()
        force = s.force_N if s else (0.0, 0.0, 0.0)
        moment = s.moment_N_m if s else (0.0, 0.0, 0.0)
        out = {f"measured_force_{a}_N": v for a, v in zip(AXES, force)}
        out.update({f"measured_moment_{a}_N_m": v for a, v in zip(AXES, moment)})
        out["frame_age_s"] = now - s.arrival_s if s else float("inf")
        out["bad_crc_frames"] = float(d.parser.bad_crc_frames)
        out["frame_rate_Hz"] = d.rate_Hz()
        return out

    def do_step(self, t: float, h: float) -> None:
        """Nothing to integrate: the sensor runs on the wall clock (lockstep: the next frame's force)."""
        if self.lockstep:
            self._force_of_step = list(self._force)

    def terminate(self) -> None:
        try:
            if self.driver is not None:
                self.driver.close()
                self.driver = None
        finally:  # the simulator ends whatever the driver's close did
            if self.simulator is not None:
                self.simulator.stop()
                self.simulator = None

    def child_failure(self) -> str | None:
        """Why the simulator (dry run) or the driver's reader thread ended unasked, else None."""
        for child in (self.simulator, self.driver):
            why = child.child_failure() if child is not None else None
            if why:
                return why
        return None

    def preflight(self) -> dict:
        d = self.driver
        return {
            "device": f"FT 300 at {self.port}" + (" (simulator)" if self.simulator else ""),
            "identification": d.identification if d else {},
            "rate_Hz": round(d.rate_Hz(), 1) if d else None,
            "limits": {"max_force_N": self.max_force_N, "stale_after_s": self.stale_after_s},
            "last_frame_age_s": round(d.age_s(), 4) if d else None,
        }
