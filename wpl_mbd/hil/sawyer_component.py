"""The Sawyer as a system-file component (``kind = "hil"``, ``model = "sawyer"``) over rosbridge.

Ports as the DART Sawyer's (``ref_pos_*``, ``ref_vel_*``, ``ext_force_*`` in; ``pos_*``,
``vel_*``, ``q_*`` out, task frame = base frame - ``task_origin_*``), plus each state's age
and the joint speeds. ``ext_force_*`` reaches the real robot nowhere (a person holds the
handle); in a dry run it is the simulated human's force on the twin's arm.

``level = "interaction"`` (the paper's): the robot's own impedance control through
``interaction_control_command`` (x, y stiffness and damping from the parameters, z and the
rotations at maximum impedance), republished every step as the heartbeat of the command
timeout; the reference goes to the robot's motion planner as Cartesian segments through the
``/motion/motion_command`` action: the segment's end is the controller planner's current
target (a re-target inside a segment, Algorithm 1's recursion, cancels the running goal and
sends the new one). ``level = "torque"``: the DART Sawyer's impedance law computed here from
the latest joint state (:class:`~wpl_mbd.hil.torque_law.ImpedanceLaw`, its explicit-law gain
limits checked at the command period 1 / ``rate_Hz``), sent every step as a JointCommand in
torque mode after ``joint_command_timeout`` is set to ``command_timeout_s``; refused at start
unless the joint-state rate measured over the connection reaches ``rate_Hz`` (docs/hil.md).

Commands go out in ``do_step`` only, after the real-time master's safety checks;
``safe_stop()`` cancels the goal and sends a ``stop`` goal, after which nothing else is sent.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..components.protocol import Component, ComponentDescription, Port
from ..components.sawyer_model import JOINT_NAMES
from ..errors import ComponentError, ConfigError
from . import ros_messages as M
from .parameters import checked_parameters

if TYPE_CHECKING:
    from .torque_law import ImpedanceLaw

AXES = ("x", "y", "z")
#: The DART Sawyer's default task origin in the base frame (m), ``dart_sawyer.TASK_ORIGIN_M``
#: (not imported: that pulls in dartpy).
TASK_ORIGIN_M = (0.10, 0.0, 0.10)
#: Joint velocity limits of right_j0..6, rad/s (models/sawyer.urdf, from the Intera URDF).
URDF_JOINT_SPEED_RAD_PER_S = (1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545)
LEVELS = ("interaction", "torque")

#: name: (unit, default, low, high, description); strings have low = high = None
PARAMETERS: dict[str, tuple] = {
    "url": ("1", "ws://localhost:9090", None, None, "rosbridge websocket of the robot"),
    "level": ("1", "interaction", None, None, '"interaction" (robot impedance + motion planner) or "torque"'),
    "stiffness_xy_N_per_m": ("N/m", 500.0, 0.0, 1e4, "interaction control K in x and y"),
    "damping_xy_N_s_per_m": ("N.s/m", 60.0, 0.0, 1e3, "interaction control D in x and y"),
    "rate_Hz": ("Hz", 100.0, 1.0, 1000.0, "torque level: the command rate asked for"),
    "stiffness_z_N_per_m": ("N/m", 5000.0, 1.0, 1e5, "torque level: K in z (interaction level: maximum impedance)"),
    "damping_z_N_s_per_m": ("N.s/m", 141.4, 0.0, 1e4, "torque level: D in z"),
    "command_timeout_s": ("s", 0.2, 0.005, 1.0, "robot falls back to holding after this silence"),
    "state_limit_s": ("s", 0.05, 0.005, 1.0, "safe stop when a robot state is older"),
    "joint_speed_fraction": ("1", 0.5, 0.01, 1.0, "safe stop above this fraction of a joint's URDF speed limit"),
    "max_waypoint_change_m": ("m", 0.05, 0.001, 1.0, "safe stop when a segment target moves more in one update"),
    "max_speed_m_per_s": ("m/s", 0.25, 0.001, 2.0, "largest segment speed sent"),
    **{
        f"task_origin_{a}_m": ("m", TASK_ORIGIN_M[i], -1.5, 1.5, f"task frame origin {a}, base frame")
        for i, a in enumerate(AXES)
    },
    **{
        f"workspace_min_{a}_m": ("m", lo, -2.0, 2.0, f"workspace box, task frame, lower {a}")
        for a, lo in zip(AXES, (-0.1, 0.2, -0.05))
    },
    **{
        f"workspace_max_{a}_m": ("m", hi, -2.0, 2.0, f"workspace box, task frame, upper {a}")
        for a, hi in zip(AXES, (0.7, 0.8, 0.05))
    },
}

DESCRIPTION = ComponentDescription(
    kind="hil_sawyer",
    inputs=tuple(Port(f"ref_pos_{a}_m", "m", f"reference hand position {a}, task frame") for a in AXES)
    + tuple(Port(f"ref_vel_{a}_m_per_s", "m/s", f"reference hand velocity {a}", 0.0) for a in AXES)
    + tuple(Port(f"ref_acc_{a}_m_per_s2", "m/s2", f"reference hand acceleration {a} (unused)", 0.0) for a in AXES)
    + tuple(
        Port(f"ext_force_{a}_N", "N", f"dry run only: the simulated human's force {a} on the twin", 0.0) for a in AXES
    )
    + tuple(
        Port(f"meas_force_{a}_N", "N", f"force sensor reading {a} (unused: the robot's own control)", 0.0) for a in AXES
    ),
    outputs=tuple(Port(f"pos_{a}_m", "m", f"hand position {a}, task frame (endpoint_state)") for a in AXES)
    + tuple(Port(f"vel_{a}_m_per_s", "m/s", f"hand velocity {a} (endpoint_state)") for a in AXES)
    + tuple(Port(f"q_{j}_rad", "rad", f"joint {j} angle (joint_states)") for j in JOINT_NAMES)
    + tuple(Port(f"dq_{j}_rad_per_s", "rad/s", f"joint {j} speed (joint_states)") for j in JOINT_NAMES)
    + (
        Port("endpoint_age_s", "s", "age of the latest endpoint_state"),
        Port("joint_state_age_s", "s", "age of the latest joint_states"),
    ),
    parameters=tuple(
        Port(k, v[0], v[4], v[1] if v[2] is not None else None, v[2], v[3]) for k, v in PARAMETERS.items()
    ),
    feedthrough=frozenset(),
    description="Rethink Sawyer over rosbridge (interaction control + motion planner, or torque)",
)


def validate_parameters(given: Mapping[str, object], file: str, where: str) -> dict:
    out = checked_parameters(
        given,
        {k: v[1] for k, v in PARAMETERS.items()},
        {k: v[0] for k, v in PARAMETERS.items()},
        {k: (v[2], v[3], False) for k, v in PARAMETERS.items() if v[2] is not None},
        file,
        where,
    )
    if out["level"] not in LEVELS:
        raise ConfigError(file, f"{where}.level", out["level"], f"must be one of {LEVELS}")
    if not str(out["url"]).startswith(("ws://", "wss://")):
        raise ConfigError(file, f"{where}.url", out["url"], "must be a websocket URL ws://host:port")
    for a in AXES:
        if out[f"workspace_min_{a}_m"] >= out[f"workspace_max_{a}_m"]:
            raise ConfigError(
                file,
                f"{where}.workspace_min_{a}_m",
                out[f"workspace_min_{a}_m"],
                f"must be < workspace_max_{a}_m = {out[f'workspace_max_{a}_m']}",
            )
    return out


class _Latest:
    """The latest message of a topic with its arrival time (time.monotonic), and a rate."""

    def __init__(self) -> None:
        self.msg: dict[str, Any] | None = None  # a rosbridge message (JSON object)
        self.arrival_s: float | None = None
        self.count = 0
        self.first_s: float | None = None
        self.lock = threading.Lock()

    def __call__(self, msg) -> None:
        now = time.monotonic()
        with self.lock:
            self.msg, self.arrival_s = msg, now
            self.count += 1
            self.first_s = self.first_s or now

    def rate_Hz(self) -> float:
        with self.lock:
            if self.count < 2:
                return 0.0
            assert self.arrival_s is not None and self.first_s is not None  # set by the first message
            return (self.count - 1) / max(1e-9, self.arrival_s - self.first_s)


def _no_delay(proto) -> None:
    """TCP_NODELAY on roslibpy's socket. Autobahn means to set it but does so before the option is
    known (and swallows the error), so Nagle stays on: a point's second small message (the segment
    after the heartbeat, the clock after the force) waited for the robot's delayed ACK, up to 40 ms
    (measured against the twin: p90 42 ms from send to receipt, 0.3 ms with the option)."""
    try:
        proto.transport.setTcpNoDelay(True)
    except Exception:  # not a TCP transport
        pass


def _send_only_while_open(proto) -> None:
    """roslibpy hands each message to the reactor thread, which sends it even after the robot closed
    the connection: Autobahn then raises "Attempt to send on a closed protocol" there, and Twisted
    prints each one as a traceback. Sent only while the websocket is open; the closed link itself is
    the adapter's error (its connection and dead-peer checks), reported once."""
    from twisted.internet import reactor

    def send(payload) -> None:
        if proto.state == proto.STATE_OPEN:
            proto.sendMessage(payload, isBinary=False, fragmentSize=None, sync=False, doNotCompress=False)

    proto.send_message = lambda payload: reactor.callFromThread(send, payload)


def _on_ready(proto) -> None:
    _no_delay(proto)
    _send_only_while_open(proto)


class SawyerComponent(Component):
    description = DESCRIPTION

    def __init__(
        self, name: str, parameters: dict, twin=None, human_force_to_twin: bool = False, start_m=(0.0, 0.5, 0.0)
    ) -> None:
        super().__init__(name)
        self.parameters = p = parameters
        self.url = twin.url if twin is not None else str(p["url"])
        self.twin = twin  # dry run: the SawyerTwin (or its process handle) behind the url
        self.to_twin = human_force_to_twin or twin is not None
        # lockstep dry run: each exchange sends /wpl_twin/clock (the twin steps to the point's time with
        # the commands sent before) and waits for the state it answers with
        self.lockstep = bool(getattr(twin, "lockstep", False))
        self._next_t = 0.0  # lockstep: the time of the next point (initialize, then do_step)
        self.level = p["level"]
        self.origin = np.array([p[f"task_origin_{a}_m"] for a in AXES])
        self.k_xy, self.d_xy = float(p["stiffness_xy_N_per_m"]), float(p["damping_xy_N_s_per_m"])
        self.workspace = (
            np.array([p[f"workspace_min_{a}_m"] for a in AXES]),
            np.array([p[f"workspace_max_{a}_m"] for a in AXES]),
        )
        self.joint_speed_limits = float(p["joint_speed_fraction"]) * np.array(URDF_JOINT_SPEED_RAD_PER_S)
        self.start_m = tuple(float(v) for v in start_m)  # torque level: the posture is the IK of the start
        self.law: ImpedanceLaw | None = None  # torque level: set by initialize
        self.segment_source: Callable[[], tuple] | None = None  # () -> (end (3,), speed m/s)
        #: the segment the safety monitor cleared at this point (SafetyMonitor.check); the only one do_step sends
        self.cleared_target: tuple | None = None
        self.ros: Any = None  # the roslibpy.Ros connection, once connected
        self.stopped = False
        self.stop_error: str | None = None
        self.goals_sent = 0
        self.cancels_sent = 0
        self.last_sent: str | None = None
        self._goal = None  # the running roslibpy actionlib Goal
        self._goal_end = None
        self._endpoint, self._joints = _Latest(), _Latest()
        self._ref = np.zeros(3)
        self._ref_vel = np.zeros(3)
        self._force = np.zeros(3)

    # -- connection -------------------------------------------------------------------------
    def connect(self, timeout_s: float = 10.0) -> None:
        if self.ros is not None:
            return
        import roslibpy
        from roslibpy.ros1.actionlib import ActionClient

        host, _, port = self.url.split("://", 1)[1].partition(":")
        self.ros = roslibpy.Ros(host=host, port=int(port or 9090))
        try:
            self.ros.run(timeout=timeout_s)
        except Exception as exc:
            raise ComponentError(self.name, None, f"cannot reach rosbridge at {self.url}: {exc}") from None
        self.ros.factory.on_ready(_on_ready)
        self._topics = {}
        for topic, cb in ((M.ENDPOINT_STATE, self._endpoint), (M.JOINT_STATES, self._joints)):
            t = roslibpy.Topic(self.ros, topic, M.TYPES[topic], queue_length=1)
            t.subscribe(cb)
            self._topics[topic] = t
        for topic in (
            M.INTERACTION_COMMAND,
            M.JOINT_COMMAND,
            M.JOINT_COMMAND_TIMEOUT,
            M.TWIN_HUMAN_FORCE,
            M.TWIN_CLOCK,
        ):
            if (topic == M.TWIN_HUMAN_FORCE and not self.to_twin) or (topic == M.TWIN_CLOCK and not self.lockstep):
                continue
            t = roslibpy.Topic(self.ros, topic, M.TYPES[topic], queue_size=1)
            t.advertise()
            self._topics[topic] = t
        if self.level == "interaction":
            self.action = ActionClient(self.ros, M.MOTION_ACTION, M.MOTION_ACTION_TYPE)
        end = time.monotonic() + timeout_s
        while (self._endpoint.msg is None or self._joints.msg is None) and time.monotonic() < end:
            time.sleep(0.005)
        if self._endpoint.msg is None or self._joints.msg is None:
            raise ComponentError(
                self.name, None, f"no endpoint_state / joint_states from {self.url} within {timeout_s} s"
            )

    def measured_state_rate_Hz(self, seconds: float = 0.5) -> float:
        """Joint-state messages per second over ``seconds`` (the loop rate the link carries)."""
        n0, t0 = self._joints.count, time.monotonic()
        time.sleep(seconds)
        return (self._joints.count - n0) / (time.monotonic() - t0)

    #: torque level: the measured rate must reach this fraction of ``rate_Hz`` (measurement noise)
    RATE_MARGIN = 0.95

    def initialize(self, t0: float) -> None:
        self.connect()
        self._next_t = t0
        if self.level == "torque":
            self._start_torque()
            return
        self._publish(M.INTERACTION_COMMAND, M.interaction_command(True, self.k_xy, self.d_xy))

    def _start_torque(self) -> None:
        rate = self.measured_state_rate_Hz()
        asked = float(self.parameters["rate_Hz"])
        if rate < self.RATE_MARGIN * asked:
            raise ComponentError(
                self.name,
                None,
                f"level = 'torque' refused: the joint-state rate measured over "
                f"{self.url} is {rate:.1f} Hz, below the asked rate_Hz = {asked:g} Hz",
            )
        from .torque_law import ImpedanceLaw

        p = self.parameters
        dart = {
            "stiffness_xy_N_per_m": self.k_xy,
            "damping_xy_N_s_per_m": self.d_xy,
            "control_period_s": 1.0 / asked,
            "stiffness_z_N_per_m": float(p["stiffness_z_N_per_m"]),
            "damping_z_N_s_per_m": float(p["damping_z_N_s_per_m"]),
            **{f"task_origin_{a}_m": float(p[f"task_origin_{a}_m"]) for a in AXES},
            **{f"start_{a}_m": v for a, v in zip(AXES, self.start_m)},
        }
        try:
            self.law = ImpedanceLaw(dart)
        except ConfigError as exc:
            raise ComponentError(self.name, None, f"level = 'torque' at rate_Hz = {asked:g}: {exc}") from None
        self._publish(M.JOINT_COMMAND_TIMEOUT, {"data": float(p["command_timeout_s"])})

    # -- protocol ---------------------------------------------------------------------------
    def set_inputs(self, values: Mapping[str, float]) -> None:
        for i, a in enumerate(AXES):
            if f"ref_pos_{a}_m" in values:
                self._ref[i] = values[f"ref_pos_{a}_m"]
            if f"ref_vel_{a}_m_per_s" in values:
                self._ref_vel[i] = values[f"ref_vel_{a}_m_per_s"]
            if f"ext_force_{a}_N" in values:
                self._force[i] = values[f"ext_force_{a}_N"]

    #: seconds a lockstep exchange waits for the twin's state at the point's time
    LOCKSTEP_WAIT_S = 30.0

    def _state_at(self, t: float) -> None:
        """Lockstep: send the twin the clock ``t`` (after the commands sent before), then wait until
        both states have come since, stamped with that time."""
        counts = (self._endpoint.count, self._joints.count)
        self._publish(M.TWIN_CLOCK, {"data": t})
        end = time.monotonic() + self.LOCKSTEP_WAIT_S
        while not all(
            m.count > n and m.msg is not None and M.stamp_s(m.msg["header"]) >= t - 1e-6
            for m, n in zip((self._endpoint, self._joints), counts)
        ):
            if time.monotonic() > end:
                raise ComponentError(
                    self.name, None, f"lockstep: no state from the twin within {self.LOCKSTEP_WAIT_S:g} s of its clock"
                )
            time.sleep(0.0002)

    def get_outputs(self) -> dict[str, float]:
        if self.lockstep:  # asked for here, so that the state is fresh when the point's checks read its age
            self._state_at(self._next_t)
        now = time.monotonic()
        with self._endpoint.lock:
            es, ea = self._endpoint.msg, self._endpoint.arrival_s
        with self._joints.lock:
            js, ja = self._joints.msg, self._joints.arrival_s
        assert es is not None and js is not None and ea is not None and ja is not None  # connect() waited for both
        pos = np.array(M.unvec(es["pose"]["position"])) - self.origin
        vel = M.unvec(es["twist"]["linear"])
        out = {f"pos_{a}_m": float(pos[i]) for i, a in enumerate(AXES)}
        out.update({f"vel_{a}_m_per_s": vel[i] for i, a in enumerate(AXES)})
        index = {n: i for i, n in enumerate(js["name"])}
        for j in JOINT_NAMES:
            out[f"q_{j}_rad"] = float(js["position"][index[j]])
            out[f"dq_{j}_rad_per_s"] = float(js["velocity"][index[j]]) if js.get("velocity") else 0.0
        out["endpoint_age_s"] = now - ea
        out["joint_state_age_s"] = now - ja
        return out

    def pending_target(self):
        """(end, speed) of the segment the next ``do_step`` would send, or None if unchanged."""
        if self.segment_source is None:
            return None
        end, speed = self.segment_source()
        end = np.asarray(end, float)
        if self._goal_end is not None and np.array_equal(end, self._goal_end):
            return None
        return end, float(speed)

    def _joint_state(self):
        with self._joints.lock:
            js = self._joints.msg
        index = {n: i for i, n in enumerate(js["name"])}
        q = np.array([js["position"][index[j]] for j in JOINT_NAMES])
        dq = np.array([js["velocity"][index[j]] for j in JOINT_NAMES])
        return q, dq

    def do_step(self, t: float, h: float) -> None:
        if self.stopped:
            return
        if self.level == "torque":
            q, dq = self._joint_state()
            assert self.law is not None  # set by initialize at the torque level
            tau = self.law.torque(q, dq, self._ref, self._ref_vel)
            self._publish(M.JOINT_COMMAND, M.joint_command_torque(JOINT_NAMES, tau))
            self.last_sent = "torque"
            if self.to_twin:
                self._publish(M.TWIN_HUMAN_FORCE, M.vec(self._force))
        else:
            self._publish(M.INTERACTION_COMMAND, M.interaction_command(True, self.k_xy, self.d_xy))
            if self.to_twin:
                self._publish(M.TWIN_HUMAN_FORCE, M.vec(self._force))
            nxt, self.cleared_target = self.cleared_target, None
            if nxt is not None:  # checked by the monitor at this point; a target planned since waits for the next
                self._send_segment(*nxt)
        self._next_t = t + h

    def _send_segment(self, end, speed) -> None:
        import roslibpy
        from roslibpy.ros1.actionlib import Goal

        if self._goal is not None and not self._goal.is_finished:
            self._goal.cancel()
            self.cancels_sent += 1
        speed = min(speed, float(self.parameters["max_speed_m_per_s"]))
        goal = Goal(self.action, roslibpy.Message(M.motion_goal("start", [end + self.origin], speed)))
        goal.send()
        self._goal, self._goal_end = goal, end
        self.goals_sent += 1
        self.last_sent = "motion"

    def _publish(self, topic: str, msg: dict) -> None:
        import roslibpy

        self._topics[topic].publish(roslibpy.Message(msg))

    def safe_stop(self) -> None:
        """Cancel the running goal, send a ``stop`` goal, then send nothing more."""
        if self.ros is None or self.stopped:
            self.stopped = True
            return
        self.stopped = True
        if self.level == "interaction":
            import roslibpy
            from roslibpy.ros1.actionlib import Goal

            if self._goal is not None and not self._goal.is_finished:
                self._goal.cancel()
                self.cancels_sent += 1
            Goal(self.action, roslibpy.Message(M.motion_goal("stop"))).send()
        elif self._joints.msg is not None:  # torque: position mode where the arm is
            self._publish(M.JOINT_COMMAND, M.joint_command_position(JOINT_NAMES, self._joint_state()[0]))
        self.last_sent = "stop"
        self._goal, self._goal_end = None, None

    def reset(self) -> None:
        """After a latched stop was reset: commands resume (the current segment is sent again)."""
        self.stopped = False

    #: seconds ``terminate`` waits for the websocket to close (roslibpy's close handshake)
    CLOSE_TIMEOUT_S = 2.0

    def terminate(self) -> None:
        """Stop the robot, close the connection: within :data:`CLOSE_TIMEOUT_S` (+ 0.05 s), whatever
        the link does (a failed stop or close is kept in ``stop_error``, the connection dropped)."""
        if self.ros is None:
            return
        try:
            self.safe_stop()
            time.sleep(0.05)  # let the stop leave before the socket closes
        except Exception as exc:  # a dead link: the robot's command timeout holds it
            self.stop_error = f"stop: {type(exc).__name__}: {exc}"
        try:
            self.ros.close(timeout=self.CLOSE_TIMEOUT_S)
        except Exception as exc:  # roslibpy's RosTimeoutError: the peer did not answer the close
            self.stop_error = f"close: {type(exc).__name__}: {exc}"
        finally:
            self.ros = None

    def child_failure(self) -> str | None:
        """Dry run: why the twin behind the link ended unasked (None while it runs, or no twin)."""
        check = getattr(self.twin, "child_failure", None)
        return check() if check is not None else None

    def preflight(self) -> dict:
        return {
            "device": f"Sawyer at {self.url} ({self.level} level)" + (" (twin)" if self.twin else ""),
            "rate_Hz": round(self._joints.rate_Hz(), 1),
            "limits": {
                "state_limit_s": self.parameters["state_limit_s"],
                "joint_speed_limits_rad_per_s": self.joint_speed_limits.round(3).tolist(),
                "max_waypoint_change_m": self.parameters["max_waypoint_change_m"],
                "workspace_task_frame_m": [self.workspace[0].tolist(), self.workspace[1].tolist()],
            },
            "last_frame_age_s": round(time.monotonic() - self._endpoint.arrival_s, 4)
            if self._endpoint.arrival_s
            else None,
        }
