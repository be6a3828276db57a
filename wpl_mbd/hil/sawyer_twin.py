"""Digital twin of the Sawyer: a rosbridge-protocol websocket server backed by the DART Sawyer.

Speaks the rosbridge v2 JSON operations a roslibpy client uses (``advertise``, ``unadvertise``,
``publish``, ``subscribe``, ``unsubscribe``, ``call_service``; an actionlib action is its
``goal``/``cancel``/``status``/``feedback``/``result`` topics). Behind it the DART Sawyer
(:class:`~wpl_mbd.components.dart_sawyer.DartSawyer`, compliant mode: Eq. 1-3 with the x, y
stiffness and damping of the interaction command, z stiff) runs on the wall clock at its
control period (1 ms), publishing ``joint_states`` and ``endpoint_state`` at 100 Hz (the SDK's
default rate). Motion segments and command timeouts run on the twin's own simulated time (its
steps x 1 ms): a twin held off the CPU catches up (up to 0.1 s) with its reference and its
timeouts where its dynamics are, not where the wall clock has gone meanwhile.

- ``interaction_control_command``: accepted when its x, y stiffness and damping are the twin's
  (the DART gains are fixed when the twin starts; others are recorded as rejected) and z is at
  maximum impedance. It is also the heartbeat: with none for ``command_timeout_s`` (0.2 s, the
  robot's exit_control_mode default) the twin aborts the running goal and holds where it is.
- ``/motion/motion_command`` goals: ``start`` runs the waypoints as straight Cartesian
  segments from the hand's position at ``max_linear_speed``; ``stop`` halts and holds; a cancel
  preempts and holds.
- ``joint_command`` in torque mode: the twin leaves the DART Sawyer's controller and applies
  the torques to a DART arm of its own (the same URDF, from the same state) while commands
  keep coming within ``joint_command_timeout`` (0.2 s unless set); after a timeout, or on a
  position-mode command (a stop), it holds the joints (joint-space PD, 5 Hz, critically
  damped, plus gravity and Coriolis), as the robot falls back to position mode.
- Dry runs: ``/wpl_twin/human_force`` (geometry_msgs/Vector3, N) is the simulated human's force
  on the hand; the service ``/wpl_twin/last_command`` returns the last command received.
- ``lockstep``: DART steps only on ``/wpl_twin/clock`` (std_msgs/Float64: the twin time to reach,
  sent by the loop after each point's commands), and the state is published once there (and to
  every new subscriber), not at 100 Hz on the wall clock. The loop waits for that state: the run
  is then the same however loaded the machine is (a dry run whose result is reproducible).
"""

from __future__ import annotations

import asyncio
import errno
import json
import math
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation
from websockets.asyncio.server import serve

from ..components.dart_sawyer import DartSawyer
from ..components.sawyer_model import JOINT_NAMES
from ..errors import WplError
from . import ros_messages as M

if TYPE_CHECKING:
    from ..components.sawyer_model import SawyerModel

STATE_RATE_HZ = 100.0
STATUS_RATE_HZ = 10.0
COMMAND_TIMEOUT_S = 0.2
#: seconds ``start`` waits for the websocket server to listen
START_TIMEOUT_S = 10.0
#: seconds ``stop`` waits for each of its two threads (DART, websocket server); the server closes
#: each client connection within ``CLOSE_TIMEOUT_S``
JOIN_TIMEOUT_S = 2.0
CLOSE_TIMEOUT_S = 1.0


class TwinError(WplError, RuntimeError):
    """The twin cannot start (its port), in one line."""


class _Motion:
    """Straight Cartesian segments at a constant speed (task frame)."""

    def __init__(self, start, points, speed) -> None:
        self.points = [np.asarray(start, float)] + [np.asarray(p, float) for p in points]
        self.speed = float(speed)
        lengths = [float(np.linalg.norm(b - a)) for a, b in zip(self.points, self.points[1:])]
        self.ends = np.cumsum([0.0] + [length / self.speed for length in lengths])
        self.t0: float | None = None  # twin time of the start, set by the first control step

    def at(self, t: float):
        """(position, velocity, index of the last waypoint reached or -1, done)."""
        assert self.t0 is not None  # the control step sets t0 before it asks
        s = t - self.t0
        if s >= self.ends[-1]:
            return self.points[-1], np.zeros(3), len(self.points) - 2, True
        k = int(np.searchsorted(self.ends, s, side="right")) - 1
        a, b = self.points[k], self.points[k + 1]
        span = self.ends[k + 1] - self.ends[k]
        u = (s - self.ends[k]) / span if span > 0 else 1.0
        return a + u * (b - a), (b - a) / span if span > 0 else np.zeros(3), k - 1, False


class SawyerTwin:
    def __init__(
        self,
        dart_parameters: dict | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        command_timeout_s: float = COMMAND_TIMEOUT_S,
        realtime: bool = True,
        lockstep: bool = False,
    ) -> None:
        params = {"mode": "compliant", **(dart_parameters or {})}
        if params["mode"] != "compliant":
            raise ValueError("the twin runs the robot's interaction control: DART mode 'compliant'")
        self.robot = DartSawyer("twin", **params)
        self.host, self.port = host, int(port)
        self.timeout_s = float(command_timeout_s)
        self.k_xy = self.robot.parameters["stiffness_xy_N_per_m"]
        self.d_xy = self.robot.parameters["damping_xy_N_s_per_m"]
        self.h = self.robot.period
        self._lock = threading.RLock()
        self.commands: list[dict] = []  # every command received: {"kind", "wall_s", ...}
        self._subs: dict[str, set] = {}
        self._goals: dict[str, dict] = {}  # id -> {"status", "text"}
        self._motion: _Motion | None = None
        self._goal_id: str | None = None
        self._hold = None
        self._force = np.zeros(3)
        self._last_heartbeat: float | None = None  # twin time of the last accepted interaction command
        self._sim_t = 0.0  # the twin's simulated time (s): the clock of its motion and its timeouts
        self.lockstep = bool(lockstep)
        self._target_steps = 0  # lockstep: the steps /wpl_twin/clock asked for
        self._clocks = 0  # lockstep: clock messages received (each is answered with the state)
        self._state_t = 0.0  # lockstep: the twin time of the current state (its steps x h)
        self._clock = threading.Condition()
        self._interaction_ok = False
        self._events: list[tuple[str, dict]] = []  # (topic, msg) to publish from the loop
        self.overruns = 0
        self.steps = 0
        self._running = False
        self._failure: str | None = None  # why a thread of the twin ended, if it did unasked
        self._loop_thread: threading.Thread | None = None
        self._dart_thread: threading.Thread | None = None
        # torque mode: (world, skeleton, hand, SawyerModel) of the twin's own arm
        self._raw: tuple[Any, Any, Any, SawyerModel] | None = None
        self._effort: list[float] | None = None  # the last torque command, and when it came
        self._effort_at: float | None = None
        self._q_hold: np.ndarray | None = None
        self._joint_timeout_s = COMMAND_TIMEOUT_S
        self._last_tau = np.zeros(7)

    # -- life cycle -----------------------------------------------------------------------
    def start(self) -> str:
        """Start the DART thread and the websocket server; returns ws://host:port."""
        self.robot.initialize(0.0)
        out = self.robot.get_outputs()
        self._pos = np.array([out[f"pos_{a}_m"] for a in "xyz"])
        self._vel = np.zeros(3)
        self._q = np.array([out[f"q_{j}_rad"] for j in JOINT_NAMES])
        self._dq = np.zeros(7)
        self._ref = self._pos.copy()
        self._ref_vel = np.zeros(3)
        self._rot_prev = None
        self._running = True
        ready = threading.Event()
        self._loop_thread = threading.Thread(target=self._serve, args=(ready,), name="twin-ws", daemon=True)
        self._loop_thread.start()
        if not ready.wait(START_TIMEOUT_S) or self._failure is not None:
            self.stop()
            raise TwinError(
                self._failure or f"the Sawyer twin's websocket server did not start within {START_TIMEOUT_S:g} s"
            )
        self._dart_thread = threading.Thread(target=self._run_dart_guarded, name="twin-dart", daemon=True)
        if self.lockstep:
            self._queue_state()  # the state at time 0, for the subscribers there are
        self._dart_thread.start()
        return self.url

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def stop(self) -> None:
        """End both threads (each within :data:`JOIN_TIMEOUT_S`) and the DART Sawyer."""
        self._running = False
        if self._dart_thread is not None:
            self._dart_thread.join(timeout=JOIN_TIMEOUT_S)
        loop, stop_event = getattr(self, "_loop", None), getattr(self, "_stop_event", None)
        if loop is not None and stop_event is not None:
            try:
                loop.call_soon_threadsafe(stop_event.set)
            except RuntimeError:  # the loop has already ended (the server failed)
                pass
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=JOIN_TIMEOUT_S)
        self.robot.terminate()

    def child_failure(self) -> str | None:
        """Why a thread of the twin ended while it runs (None while both run, or after ``stop``)."""
        if not self._running:
            return None
        for t in (self._loop_thread, self._dart_thread):
            if t is not None and not t.is_alive():
                return f"the Sawyer twin's {t.name} thread ended: {self._failure or 'no error recorded'}"
        return None

    def last_command(self) -> dict | None:
        with self._lock:
            return dict(self.commands[-1]) if self.commands else None

    def _record(self, kind: str, **info) -> None:
        with self._lock:
            self.commands.append({"kind": kind, "wall_s": time.time(), **info})
            if len(self.commands) > 10000:
                del self.commands[:5000]

    # -- DART on the wall clock -------------------------------------------------------------
    def _run_dart_guarded(self) -> None:
        try:
            self._run_lockstep() if self.lockstep else self._run_dart()
        except BaseException as exc:  # recorded for child_failure
            self._failure = f"{type(exc).__name__}: {exc}"
            raise

    def _run_dart(self) -> None:
        t0 = time.monotonic()
        n = 0
        rate_every = max(1, round(1.0 / (STATE_RATE_HZ * self.h)))
        while self._running:
            due = int((time.monotonic() - t0) / self.h)
            if due - n > 100:  # more than 0.1 s behind: skip ahead (counted), do not race
                self.overruns += due - n - 1
                n = due - 1
            while n < due:
                self._control_step(n * self.h)
                n += 1
                if n % rate_every == 0:
                    self._queue_state()
            time.sleep(max(0.0, t0 + (n + 1) * self.h - time.monotonic()))

    def _run_lockstep(self) -> None:
        """Step to each time /wpl_twin/clock asks for, then publish the state there."""
        n = answered = 0
        while self._running:
            with self._clock:
                while self._running and self._clocks <= answered:
                    self._clock.wait(0.1)
                target, answered = self._target_steps, self._clocks
            while n < target and self._running:
                self._control_step(n * self.h)
                n += 1
            self._state_t = n * self.h
            self._queue_state()

    def _on_clock(self, t_s: float) -> None:
        with self._clock:
            self._target_steps = max(self._target_steps, round(t_s / self.h))
            self._clocks += 1
            self._clock.notify()

    def _enter_torque_mode(self) -> None:
        import dartpy as dart

        from ..components.sawyer_model import SawyerModel, load_skeleton

        world = dart.simulation.World()
        world.setTimeStep(self.h)
        world.setGravity(np.array([0.0, 0.0, -9.81]))
        skel = load_skeleton(self.robot.parameters["urdf_path"])
        skel.setPositions(self.robot.q)
        skel.setVelocities(self.robot.dq)
        world.addSkeleton(skel)
        self._raw = (world, skel, skel.getBodyNode("right_hand"), SawyerModel(skeleton=skel))
        self._halt("torque mode", M.ABORTED)

    def _torque_step(self) -> None:
        assert self._raw is not None  # called in torque mode only
        world, skel, hand, model = self._raw
        now = self._sim_t
        with self._lock:
            fresh = (
                self._effort is not None
                and self._effort_at is not None  # set with _effort
                and now - self._effort_at <= self._joint_timeout_s
            )
            effort, force = (np.array(self._effort) if fresh else None), self._force.copy()
            if not fresh and self._q_hold is None:
                self._q_hold = np.array(skel.getPositions())
                self._record("torque_timeout_hold")
            hold = self._q_hold
        q, dq = np.array(skel.getPositions()), np.array(skel.getVelocities())
        if effort is None:
            assert hold is not None  # set above when the effort is not fresh
            w = 2 * math.pi * 5.0
            tau = model.mass_matrix() @ (w * w * (hold - q) - 2 * w * dq) + model.coriolis() + model.gravity()
        else:
            tau = effort
        tau = np.clip(tau, -self.robot.effort_limits, self.robot.effort_limits)
        skel.setForces(tau)
        if np.any(force != 0.0):
            hand.setExtForce(force, np.zeros(3), False, True)
        world.step()
        q, dq = np.array(skel.getPositions()), np.array(skel.getVelocities())
        jv = model.linear_jacobian()
        with self._lock:
            self._pos = model.hand_position() - self.robot.origin
            self._vel = jv @ dq
            self._q, self._dq = q, dq
        self._last_tau = tau
        self.steps += 1

    def _control_step(self, t: float) -> None:
        self._sim_t = t
        if self._raw is not None:
            self._torque_step()
            return
        with self._lock:
            if self._last_heartbeat is not None and t - self._last_heartbeat > self.timeout_s:
                self._last_heartbeat = None
                self._halt("command timeout", M.ABORTED)
            if self._motion is not None:
                if self._motion.t0 is None:
                    self._motion.t0 = t
                p, v, k, done = self._motion.at(t)
                self._ref, self._ref_vel = p, v
                if done:
                    self._finish_goal(M.SUCCEEDED, True, len(self._motion.points) - 2, "")
                    self._motion = None
                    self._ref_vel = np.zeros(3)
            force = self._force.copy()
            ref, ref_vel = self._ref.copy(), self._ref_vel.copy()
        r = self.robot
        r.set_inputs(
            {
                **{f"ref_pos_{a}_m": ref[i] for i, a in enumerate("xyz")},
                **{f"ref_vel_{a}_m_per_s": ref_vel[i] for i, a in enumerate("xyz")},
                **{f"ext_force_{a}_N": force[i] for i, a in enumerate("xyz")},
            }
        )
        r.do_step(t, self.h)
        out = r.get_outputs()
        with self._lock:
            self._pos = np.array([out["pos_x_m"], out["pos_y_m"], out["pos_z_m"]])
            self._vel = np.array([out["vel_x_m_per_s"], out["vel_y_m_per_s"], out["vel_z_m_per_s"]])
            self._q = np.array([out[f"q_{j}_rad"] for j in JOINT_NAMES])
        self._dq = r.dq
        self.steps += 1

    def _halt(self, why: str, status: int) -> None:
        """Hold where the hand is (lock held); end the running goal with ``status``."""
        self._ref, self._ref_vel = self._pos.copy(), np.zeros(3)
        if self._motion is not None:
            self._finish_goal(status, False, -2, why)
            self._motion = None

    def _finish_goal(self, status: int, ok: bool, last: int, text: str) -> None:
        gid = self._goal_id
        if gid is None:
            return
        self._goals[gid] = {"status": status, "text": text}
        st = {"goal_id": {"stamp": M.stamp(), "id": gid}, "status": status, "text": text}
        self._events.append(
            (
                M.MOTION_ACTION + "/result",
                {
                    "header": M.header(),
                    "status": st,
                    "result": {"result": ok, "errorId": "" if ok else text, "last_successful_waypoint": last},
                },
            )
        )
        self._goal_id = None

    def _queue_state(self) -> None:
        t = self._state_t if self.lockstep else None  # lockstep: stamped with the twin time it is the state of
        with self._lock:
            pos, vel, q, dq = self._pos.copy(), self._vel.copy(), self._q.copy(), np.array(self._dq)
        base = pos + self.robot.origin
        rot = self.robot.model.hand_rotation(q)
        omega = self.robot.model.angular_jacobian(q).dot(dq)
        quat = Rotation.from_matrix(rot).as_quat()  # x, y, z, w
        tau = self._last_tau if self._raw is not None else self.robot.last_torque
        js = {
            "header": M.header(self.steps, t=t),
            "name": list(JOINT_NAMES),
            "position": q.tolist(),
            "velocity": dq.tolist(),
            "effort": np.asarray(tau).tolist(),
        }
        es = {
            "header": M.header(self.steps, t=t),
            "pose": {"position": M.vec(base), "orientation": dict(zip("xyzw", map(float, quat)))},
            "twist": {"linear": M.vec(vel), "angular": M.vec(omega)},
            "wrench": {"force": M.vec(self._force), "torque": M.vec((0, 0, 0))},
            "valid": True,
        }
        with self._lock:
            self._events.append((M.JOINT_STATES, js))
            self._events.append((M.ENDPOINT_STATE, es))
        try:
            self._loop.call_soon_threadsafe(self._wake.set)
        except RuntimeError:  # the server is shutting down
            pass

    # -- rosbridge ------------------------------------------------------------------------
    def _serve(self, ready: threading.Event) -> None:
        try:
            asyncio.run(self._main(ready))
        except OSError as exc:  # cannot listen: the cause in one line, for start() to raise
            self._failure = self._listen_error(exc)
        except BaseException as exc:
            self._failure = f"the Sawyer twin's websocket server failed: {type(exc).__name__}: {exc}"
        finally:
            ready.set()

    def _listen_error(self, exc: OSError) -> str:
        where = f"the Sawyer twin cannot listen on {self.host}:{self.port}"
        if exc.errno == errno.EADDRINUSE:
            return f"{where}: the port is in use (EADDRINUSE); choose another --port, or 0 for any free port"
        if exc.errno == errno.EACCES:
            return f"{where}: permission denied (EACCES; ports below 1024 need privileges); choose another --port"
        return f"{where}: {exc.strerror or exc}"

    async def _main(self, ready: threading.Event) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop_event = asyncio.Event()
        self._wake = asyncio.Event()
        async with serve(
            self._client, self.host, self.port, max_size=2**22, compression=None, close_timeout=CLOSE_TIMEOUT_S
        ) as server:
            self.port = server.sockets[0].getsockname()[1]
            ready.set()
            pump = asyncio.create_task(self._pump())
            status = asyncio.create_task(self._status())
            await self._stop_event.wait()
            pump.cancel()
            status.cancel()

    async def _send(self, topic: str, msg: dict) -> None:
        subs = self._subs.get(topic)
        if not subs:
            return
        text = json.dumps({"op": "publish", "topic": topic, "msg": msg})
        for ws in list(subs):
            try:
                await ws.send(text)
            except Exception:  # a client gone mid-send: drop it
                subs.discard(ws)

    async def _pump(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            with self._lock:
                events, self._events = self._events, []
            for topic, msg in events:
                await self._send(topic, msg)

    async def _status(self) -> None:
        while True:
            with self._lock:
                items = list(self._goals.items())[-10:]
                if self._goal_id is not None:
                    items.append((self._goal_id, {"status": M.ACTIVE, "text": ""}))
            await self._send(
                M.MOTION_ACTION + "/status",
                {
                    "header": M.header(),
                    "status_list": [
                        {"goal_id": {"stamp": M.stamp(), "id": gid}, "status": g["status"], "text": g["text"]}
                        for gid, g in items
                    ],
                },
            )
            await asyncio.sleep(1.0 / STATUS_RATE_HZ)

    async def _client(self, ws) -> None:
        try:
            async for text in ws:
                try:
                    op = json.loads(text)
                except json.JSONDecodeError:
                    continue
                await self._op(ws, op)
        except Exception:  # the connection dropped: the command timeout takes over
            pass
        finally:
            for subs in self._subs.values():
                subs.discard(ws)

    async def _op(self, ws, op: dict) -> None:
        kind = op.get("op")
        if kind == "subscribe":
            self._subs.setdefault(op["topic"], set()).add(ws)
            if self.lockstep and op["topic"] in (M.ENDPOINT_STATE, M.JOINT_STATES):
                self._queue_state()  # the state now: in lockstep it comes only when the time moves
        elif kind == "unsubscribe":
            self._subs.get(op["topic"], set()).discard(ws)
        elif kind in ("advertise", "unadvertise", "set_level", "status"):
            pass
        elif kind == "publish":
            self._on_publish(op["topic"], op.get("msg", {}))
            self._wake.set()
        elif kind == "call_service":
            values: dict[str, object] | str = {}
            ok = True
            if op.get("service") == M.TWIN_LAST_COMMAND:
                last = self.last_command() or {}
                values = {"kind": last.get("kind", ""), "count": len(self.commands)}
            else:
                ok = False
                values = f"the twin offers no service {op.get('service')!r}"
            await ws.send(
                json.dumps(
                    {
                        "op": "service_response",
                        "service": op.get("service"),
                        "id": op.get("id"),
                        "values": values,
                        "result": ok,
                    }
                )
            )

    def _on_publish(self, topic: str, msg: dict) -> None:
        now = self._sim_t  # the twin's time: a command's age is measured on the clock the arm moves by
        if topic == M.TWIN_HUMAN_FORCE:
            with self._lock:
                self._force = np.array(M.unvec(msg))
        elif topic == M.TWIN_CLOCK:
            if self.lockstep:
                self._on_clock(float(msg["data"]))
        elif topic == M.INTERACTION_COMMAND:
            ok = (
                msg.get("interaction_control_active", False)
                and math.isclose(msg["K_impedance"][0], self.k_xy)
                and math.isclose(msg["K_impedance"][1], self.k_xy)
                and math.isclose(msg["D_impedance"][0], self.d_xy)
                and math.isclose(msg["D_impedance"][1], self.d_xy)
                and msg["max_impedance"][2]
            )
            with self._lock:
                if ok:
                    self._last_heartbeat = now
                if ok != self._interaction_ok or not ok:
                    self._record(
                        "interaction" if ok else "interaction_rejected",
                        K=msg.get("K_impedance"),
                        D=msg.get("D_impedance"),
                    )
                self._interaction_ok = ok
        elif topic == M.MOTION_ACTION + "/goal":
            self._on_goal(msg)
        elif topic == M.MOTION_ACTION + "/cancel":
            gid = msg.get("id", "")
            self._record("cancel", goal=gid)
            with self._lock:
                if self._goal_id is not None and gid in ("", self._goal_id):
                    self._halt("preempted", M.PREEMPTED)
        elif topic == M.JOINT_COMMAND:
            self._on_joint_command(msg, now)
        elif topic == M.JOINT_COMMAND_TIMEOUT:
            self._record("joint_command_timeout", data=msg.get("data"))
            with self._lock:
                self._joint_timeout_s = float(msg["data"])

    def _on_joint_command(self, msg: dict, now: float) -> None:
        mode, names = msg.get("mode"), list(msg.get("names", []))
        if names != list(JOINT_NAMES):
            self._record("joint_command_rejected", mode=mode, why="names must be right_j0..right_j6 in order")
            return
        if mode == M.TORQUE_MODE:
            with self._lock:
                if self._raw is None:
                    self._enter_torque_mode()
                    self._record("torque")
                self._effort, self._effort_at, self._q_hold = list(msg["effort"]), now, None
        elif mode == M.POSITION_MODE:
            self._record("stop")
            with self._lock:
                self._effort = None
                self._q_hold = np.array(msg["position"], dtype=float)
        else:
            self._record("joint_command_rejected", mode=mode, why="the twin runs torque and position modes")

    def _on_goal(self, msg: dict) -> None:
        gid = msg["goal_id"]["id"]
        goal = msg["goal"]
        command = goal.get("command")
        wps = goal.get("trajectory", {}).get("waypoints", [])
        points = [np.array(M.unvec(w["pose"]["pose"]["position"])) - self.robot.origin for w in wps]
        with self._lock:
            if self._goal_id is not None:  # a new goal preempts the running one (actionlib)
                self._halt("preempted by a new goal", M.PREEMPTED)
            self._goal_id = gid
            if command == "stop":
                self._record("stop", goal=gid)
                self._halt("stop", M.SUCCEEDED)
                self._goal_id = gid
                self._finish_goal(M.SUCCEEDED, True, -1, "")
            elif command == "start" and points:
                speed = float(wps[0]["options"]["max_linear_speed"])
                self._record("motion", goal=gid, target=points[-1].tolist(), speed=speed)
                if self._last_heartbeat is None:
                    self._finish_goal(M.REJECTED, False, -2, "interaction control not active")
                else:
                    self._motion = _Motion(self._pos.copy(), points, speed)
            else:
                self._record("goal_rejected", goal=gid, command=command)
                self._finish_goal(M.REJECTED, False, -2, f"unsupported command {command!r}")
