"""Building ``kind = "hil"`` slots: the real device, or in a dry run its simulator / twin.

The registry entries (``wpl_mbd.assembly.registry``, kind ``hil``: ``ft300``, ``sawyer``) are
registered when ``wpl_mbd.hil`` is imported. They build only inside ``hil_components(dry_run)``
(what ``wpl-mbd hil run`` uses); elsewhere a hil slot is refused. Everything a dry run starts
(a simulator thread, a twin process) is owned by the component and ends with its ``terminate``.
"""

from __future__ import annotations

import ctypes
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import ConfigError, WplError
from . import ft300_component, sawyer_component
from .ft300_component import Ft300Component
from .sawyer_component import SawyerComponent

MODELS = ("ft300", "sawyer")


def _die_with_parent() -> None:
    """In the child: SIGTERM when the parent dies (Linux prctl PR_SET_PDEATHSIG), so a killed
    run leaves no twin behind."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except OSError:
        pass


class TwinProcess:
    """``wpl-mbd hil sawyer-twin`` in a child process (its own core for DART); ``url``, ``stop``.

    Every wait is bounded: the start line within ``start_timeout_s``, the end after SIGINT within
    :data:`STOP_TIMEOUT_S` (then SIGKILL, and as long again to reap it)."""

    #: seconds the twin has to end after SIGINT (its own stop joins two threads of 2 s each)
    STOP_TIMEOUT_S = 5.0
    #: seconds to wait for the twin's start line (DART loads the URDF first)
    START_TIMEOUT_S = 60.0

    def __init__(
        self, dart_parameters: dict, port: int = 0, start_timeout_s: float = START_TIMEOUT_S, lockstep: bool = False
    ) -> None:
        root = Path(__file__).resolve().parents[2]
        self.lockstep = bool(lockstep)  # the twin steps on /wpl_twin/clock only
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
        self._stopping = False
        self._stderr = tempfile.TemporaryFile()  # read only when the twin fails to start: never fills a pipe
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "wpl_mbd.cli",
                "hil",
                "sawyer-twin",
                "--port",
                str(port),
                "--dart",
                json.dumps(dart_parameters),
                *(["--lockstep"] if lockstep else []),
            ],
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            env=env,
            preexec_fn=_die_with_parent,
            start_new_session=True,
        )  # a Ctrl-C at the terminal reaches the run, not the "robot"
        try:
            line = self._start_line(start_timeout_s)
        except BaseException:
            self.stop()
            raise
        if not line.startswith("sawyer twin: ws://"):
            from .ft300_sim_process import exit_text

            try:  # it printed something else, or ended: its last error line once it has ended
                self.proc.wait(timeout=self.STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                pass
            said = self._last_error_line()
            self.stop()
            raise WplError(
                "the Sawyer twin did not start: "
                + (said or f"wpl-mbd hil sawyer-twin printed {line.strip()!r} and {exit_text(self.proc.poll())}")
            )
        self.url = line.split()[2]

    def _start_line(self, timeout_s: float) -> str:
        """The child's first stdout line, or what it printed by the deadline / its end."""
        assert self.proc.stdout is not None  # stdout=PIPE
        fd, data = self.proc.stdout.fileno(), b""
        end = time.monotonic() + timeout_s
        while b"\n" not in data:
            left = end - time.monotonic()
            if left <= 0:
                raise WplError(f"the Sawyer twin (pid {self.proc.pid}) printed no start line within {timeout_s:g} s")
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:  # the twin ended
                    break
                data += chunk
        return data.decode("utf-8", "replace").partition("\n")[0]

    def _last_error_line(self) -> str:
        self._stderr.seek(0)
        lines = [s for s in self._stderr.read().decode("utf-8", "replace").splitlines() if s.strip()]
        return lines[-1].removeprefix("error: ") if lines else ""

    def child_failure(self) -> str | None:
        """Why the twin ended, if it did without being told to (None while it runs or after ``stop``)."""
        if self._stopping:
            return None
        code = self.proc.poll()
        if code is None:
            return None
        from .ft300_sim_process import exit_text

        return f"the Sawyer twin process (pid {self.proc.pid}) ended: {exit_text(code)}"

    def stop(self) -> None:
        """SIGINT, SIGKILL after :data:`STOP_TIMEOUT_S`; returns within twice that."""
        self._stopping = True
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=self.STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                try:
                    self.proc.wait(timeout=self.STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:  # not reaped (uninterruptible in the kernel): leave it
                    pass
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._stderr.close()


def twin_parameters(params: dict, bindings: dict) -> dict:
    """The DART Sawyer of the twin: the component's gains and task frame, the scenario's start."""
    out = {
        "mode": "compliant",
        "stiffness_xy_N_per_m": float(params["stiffness_xy_N_per_m"]),
        "damping_xy_N_s_per_m": float(params["damping_xy_N_s_per_m"]),
    }
    for a in "xyz":
        out[f"task_origin_{a}_m"] = float(params[f"task_origin_{a}_m"])
        if f"start_{a}_m" in bindings:
            out[f"start_{a}_m"] = float(bindings[f"start_{a}_m"])
    return out


class _DryRunSawyer(SawyerComponent):
    def terminate(self) -> None:
        try:
            super().terminate()
        finally:
            if self.twin is not None:
                self.twin.stop()
                self.twin = None


_state: dict[str, Any] = {"dry_run": None, "built": None, "lockstep": False}  # set inside hil_components()


def _start(scenario) -> dict:
    if scenario is None:
        return {}
    start = scenario.initial_waypoints()[0]
    return {f"start_{a}_m": float(v) for a, v in zip("xyz", start)}


def build_hil(name: str, model: str, params: dict, ctx, dry_run: bool, seed: int = 0, lockstep: bool = False):
    """The component of a hil slot: the device, or in a dry run its simulator / twin (``lockstep``:
    they step with the loop's points, see docs/hil.md)."""
    where = f"components.{name}.parameters"
    if model == "ft300":
        p = ft300_component.validate_parameters(params, ctx.file, where)
        sim = None
        if dry_run:  # the simulator in its own process: it does not share the loop's interpreter
            from .ft300_sim_process import Ft300SimulatorProcess

            sim = Ft300SimulatorProcess(rate_Hz=float(p["sample_rate_Hz"]), seed=seed, lockstep=lockstep)
            sim.start()
        return Ft300Component(name, p, simulator=sim)
    if model == "sawyer":
        p = sawyer_component.validate_parameters(params, ctx.file, where)
        start = _start(ctx.scenario)
        start_m = tuple(start[f"start_{a}_m"] for a in "xyz") if start else (0.0, 0.5, 0.0)
        if dry_run:
            twin = TwinProcess(twin_parameters(p, start), lockstep=lockstep)
            return _DryRunSawyer(name, p, twin=twin, start_m=start_m)
        return SawyerComponent(name, p, start_m=start_m)
    raise ConfigError(ctx.file, f"components.{name}.model", model, f"hil models are {MODELS}")


def _factory(model: str):
    def factory(name: str, params: dict, ctx):
        if _state["dry_run"] is None:
            raise ConfigError(
                ctx.file,
                f"components.{name}.kind",
                "hil",
                "hardware-in-the-loop components run only under `wpl-mbd hil run` (docs/hil.md)",
            )
        comp = build_hil(
            name, model, params, ctx, _state["dry_run"], seed=len(_state["built"]), lockstep=_state["lockstep"]
        )
        _state["built"].append(comp)
        return comp

    return factory


def register_models() -> None:
    from ..assembly.registry import register_factory

    register_factory("hil", "ft300", ft300_component.DESCRIPTION, _factory("ft300"))
    register_factory("hil", "sawyer", sawyer_component.DESCRIPTION, _factory("sawyer"))


@contextmanager
def hil_components(dry_run: bool, lockstep: bool = False):
    """Within: system files build their hil slots (dry run: simulator / twin, ``lockstep`` or on the
    wall clock); yields the list of hil components built, so a failed build can terminate them."""
    register_models()
    built: list = []
    previous = dict(_state)
    _state.update(dry_run=bool(dry_run), built=built, lockstep=bool(lockstep))
    try:
        yield built
    except BaseException:
        for comp in built:  # every one, whatever the others do
            try:
                comp.terminate()
            except Exception:
                pass
        raise
    finally:
        _state.update(previous)
