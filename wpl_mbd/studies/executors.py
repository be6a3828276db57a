"""Where a study's cases run: one process per case on this machine, or a Dask distributed cluster.

Both call ``on_done(case, result)`` in the driver as each case finishes, in finishing order.
A case whose process dies (a crash in an FMU, a kill) is reported as a failed case with the
exit code or the cluster's message; the other cases go on.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import signal
import uuid
from collections import deque
from collections.abc import Callable
from multiprocessing import forkserver, resource_tracker
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from .case_run import run_case
from .interrupts import SweepSignals, checkpoint, children_immune

OnStart = Callable[[dict], None]
OnDone = Callable[[dict, dict], None]
#: After SIGTERM, a case process that has not ended within this time is killed.
STOP_GRACE_S = 5.0
#: How often the Dask executor looks for finished cases when it also watches for signals.
POLL_S = 0.1

#: Imported once by the forkserver, so a case's process starts with them (a missing one is skipped).
_PRELOAD = [
    "wpl_mbd.studies.case_run",
    "wpl_mbd.assembly",
    "wpl_mbd.reproduce",
    "wpl_mbd.evaluation.metrics",
    "wpl_mbd.components.fmu",
    "wpl_mbd.components.dart_sawyer",
]


def crashed(case: dict, message: str) -> dict:
    """The result of a case that produced none (its process or worker died)."""
    return {"case_id": case["case_id"], "error": message, "iterations": [], "method": case["content"]["method"]}


def _child(case: dict, file: str, conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver decides; an interrupt there terminates us
    result = run_case(case, file)
    try:
        conn.send(result)
    except (BrokenPipeError, OSError):  # the driver is gone: nobody records this case
        pass
    conn.close()


class ProcessPerCase:
    """Up to ``workers`` cases at a time, each in its own process forked from a preloaded server.

    A process per case isolates crashes (no shared pool to break) and starts in milliseconds
    from the forkserver, which has imported the builder once.
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self.ctx = mp.get_context("forkserver")
        self.ctx.set_forkserver_preload(_PRELOAD)

    def describe(self) -> str:
        return f"{self.workers} local process(es), one per case"

    def run(
        self,
        cases: list[dict],
        file: str,
        on_start: OnStart,
        on_done: OnDone,
        signals: SweepSignals | None = None,
    ) -> None:
        """Run ``cases``; with ``signals``, stop at the first check after a SIGINT / SIGTERM (its
        pipe wakes the wait): the running cases are terminated and not recorded, a case whose
        process died after the signal is not recorded either (the signal may have killed it)."""
        pending = deque(cases)
        running: dict[Connection, tuple[BaseProcess, dict]] = {}
        resource_tracker.ensure_running()  # first: its start unblocks SIGINT (it ignores SIGINT itself)
        with children_immune():  # the forkserver, and every case process it forks, ignore a terminal's Ctrl-C
            forkserver.ensure_running()
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    if signals is not None:
                        signals.check()
                    case = pending.popleft()
                    recv, send = self.ctx.Pipe(duplex=False)
                    # not daemonic: a case may start processes of its own (isolated FMUs)
                    proc = self.ctx.Process(target=_child, args=(case, file, send), name=f"case-{case['case_id']}")
                    running[recv] = (proc, case)  # before start: an exception in start() still terminates it
                    proc.start()
                    send.close()
                    checkpoint("case-started")
                    on_start(case)
                woken: list = [signals] if signals is not None else []
                for ready in wait([*running, *woken]):
                    if ready is signals:
                        continue
                    assert isinstance(ready, Connection)
                    child, case = running.pop(ready)
                    try:
                        result = ready.recv()
                    except (EOFError, OSError):
                        child.join()
                        code = child.exitcode
                        how = (
                            f"signal {signal.Signals(-code).name}"
                            if code is not None and code < 0
                            else f"exit code {code}"
                        )
                        result = crashed(case, f"the case's process died without a result ({how})")
                        if signals is not None and signals.requested:  # perhaps killed by the same Ctrl-C
                            result = None
                    ready.close()
                    child.join()
                    checkpoint("case-result")
                    if result is not None:
                        on_done(case, result)
                if signals is not None:
                    signals.check()
        finally:
            _stop(proc for proc, _ in running.values())  # interrupted: unfinished cases are not recorded
            for conn in running:
                conn.close()
            checkpoint("shutdown")


def _stop(procs) -> None:
    """Terminate the processes (SIGTERM), then kill what is still alive after STOP_GRACE_S."""
    procs = [p for p in procs if p.pid is not None]
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(STOP_GRACE_S)
        if proc.exitcode is None:
            proc.kill()
            proc.join()


#: What a client needs for a ``tls://`` scheduler, as Dask's config keys (``distributed.Security()``
#: reads them; the key may be in the certificate's file): docs/studies.md, "On a cluster"
TLS_CLIENT_KEYS = ("distributed.comm.tls.ca-file", "distributed.comm.tls.client.cert")
TLS_CLIENT_KEY_FILE = "distributed.comm.tls.client.key"


def flat_config(config: dict, prefix: str = "") -> dict:
    """A nested Dask config mapping as dotted keys, for ``dask.config.set`` (which would replace a
    whole nested section given as one value)."""
    out = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flat_config(value, name + "."))
        else:
            out[name] = value
    return out


def check_tls(address: str, where: str) -> None:
    """A ``tls://`` address needs the CA and the client certificate in Dask's config (a Dask config
    file given to --scheduler, Dask's own config files or DASK_* variables), each an existing file."""
    if not address.startswith("tls://"):
        return
    import dask

    from ..errors import ConfigError

    for key in (*TLS_CLIENT_KEYS, TLS_CLIENT_KEY_FILE):
        value = dask.config.get(key, None)
        if value is None and key in TLS_CLIENT_KEYS:
            raise ConfigError(
                where,
                key,
                None,
                f"a tls:// scheduler ({address}) needs the CA file and this client's certificate: set "
                f"{', '.join(TLS_CLIENT_KEYS)} (and {TLS_CLIENT_KEY_FILE}) in the Dask config file given to "
                "--scheduler, or as DASK_DISTRIBUTED__COMM__TLS__... variables (docs/studies.md)",
            )
        if value is not None and not Path(str(value)).is_file():
            raise ConfigError(where, key, value, "no such file (a PEM file for the scheduler's TLS)")


#: How long the client tries to reach the scheduler unless Dask's config sets CONNECT_KEY (Dask's own
#: default, 30 s, is long to wait for a mistyped address): docs/studies.md, "On a cluster"
CONNECT_TIMEOUT_S = 10.0
CONNECT_KEY = "distributed.comm.timeouts.connect"


def connect_timeout() -> float:
    """Seconds to try to reach the scheduler: CONNECT_KEY when set (a Dask config file given to --scheduler,
    Dask's own config files, ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT``), else CONNECT_TIMEOUT_S."""
    import dask
    from dask.utils import parse_timedelta

    value = dask.config.get(CONNECT_KEY, None)
    default = dask.config.get(CONNECT_KEY, None, config=dask.config.merge(*dask.config.defaults))
    user = dask.config.get(CONNECT_KEY, None, config=dask.config.collect())  # files and DASK_* variables
    if value is None or (value == default and user is None):
        return CONNECT_TIMEOUT_S
    return float(parse_timedelta(value, default="s"))


def check_reachable(address: str) -> None:
    """One TCP connection to a ``tcp://`` or ``tls://`` scheduler within :func:`connect_timeout`; a WplError
    (one line: refused, unknown host, no answer) when it fails (Dask itself would retry until its timeout,
    then raise)."""
    import socket

    from ..errors import ConfigError, WplError

    scheme, _, rest = address.partition("://")
    if scheme not in ("tcp", "tls"):
        return
    host, sep, port = rest.rstrip("/").rpartition(":")
    host = host.strip("[]")  # [::1]:8786
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError("<command line>", "--scheduler", address, "a scheduler address is SCHEME://HOST:PORT")
    timeout = connect_timeout()
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
        reason = _handshake(address, timeout)  # something listens there: is it a Dask scheduler?
    except TimeoutError:
        reason = f"no answer within {timeout:g} s (Dask's {CONNECT_KEY} sets how long to wait)"
    except socket.gaierror as exc:
        reason = f"unknown host {host!r} ({exc.strerror})"
    except OSError as exc:
        reason = (exc.strerror or str(exc)).lower()  # connection refused, network is unreachable
    if reason is not None:
        raise WplError(f"cannot reach the Dask scheduler at {address}: {reason}")


def _handshake(address: str, timeout: float) -> str | None:
    """Dask's connection handshake with ``address`` within ``timeout`` (Dask waits for the peer's answer
    without a limit: a port of another service that never answers would hang the client); None when it
    answered, else why not. In a thread of its own, with its own event loop (the caller may have one)."""
    import asyncio
    import threading

    from distributed.comm import connect
    from distributed.security import Security

    outcome: dict[str, BaseException | None] = {}

    async def probe() -> None:
        args = Security().get_connection_args("client")
        comm = await asyncio.wait_for(connect(address, timeout=timeout, **args), timeout)
        await comm.close()

    def target() -> None:
        try:
            asyncio.run(probe())
            outcome["error"] = None
        except BaseException as exc:  # reported by the caller
            outcome["error"] = exc

    thread = threading.Thread(target=target, name="wpl-mbd-dask-handshake", daemon=True)
    thread.start()
    thread.join(timeout + 1.0)
    if "error" not in outcome or isinstance(outcome["error"], (TimeoutError, asyncio.TimeoutError)):
        return (
            f"a connection opens but no Dask scheduler answers within {timeout:g} s (another service's port?); "
            f"Dask's {CONNECT_KEY} sets how long to wait"
        )
    exc = outcome["error"]
    return None if exc is None else _first_line(exc)


def _first_line(exc: BaseException) -> str:
    """An exception of Dask's in one line, without its ``in <TCP (closed) ...>:`` prefix."""
    import re

    text = (str(exc).strip().splitlines() or [""])[0]
    text = re.sub(r"^in <[^>]*>: ", "", text)
    return text or type(exc).__name__


def _written_address(path: str) -> str:
    """The address a scheduler file holds, or "" (Dask says what is wrong with the file)."""
    try:
        written = json.loads(Path(path).read_text()).get("address", "")
    except (OSError, ValueError, AttributeError):
        return ""
    return written if isinstance(written, str) else ""


def _connect(address: str, client: Callable[[], Any]):
    """``client()``, or a WplError (one line) when Dask cannot connect in time (or the TLS handshake fails)."""
    from ..errors import WplError

    try:
        return client()
    except OSError as exc:  # Dask's "Timed out trying to connect to ... after 10 s", ssl errors
        raise WplError(
            f"cannot connect to the Dask scheduler at {address}: {_first_line(exc)} "
            f"(Dask's {CONNECT_KEY} sets how long to wait)"
        ) from None


class DaskCluster:
    """A Dask distributed cluster: ``local`` (a LocalCluster of ``workers``), ``tcp://host:port`` or
    ``tls://host:port``, a scheduler file (``.json``, from ``dask scheduler --scheduler-file``) or a
    Dask config file (``.yaml``, with ``scheduler-address``; its other settings, e.g.
    ``distributed.comm.tls.*``, apply to the client for the run)."""

    def __init__(self, address: str, workers: int | None = None) -> None:
        from ..errors import ConfigError

        self.address, self.workers, self._cluster = address, workers, None
        self._settings = contextlib.ExitStack()  # a Dask config file's settings, held for the run
        a = address
        if a.endswith((".json", ".yaml", ".yml")):
            if not Path(a).is_file():
                raise ConfigError(a, "--scheduler", a, "no such scheduler file (.json) or Dask config file (.yaml)")
            if a.endswith((".yaml", ".yml")):
                self._config_address(a)
        elif a != "local" and "://" not in a:
            raise ConfigError(
                "<command line>",
                "--scheduler",
                a,
                "'local', tcp://HOST:PORT, a scheduler file (.json) or a Dask config file (.yaml)",
            )

    @staticmethod
    def _config_of(path: str) -> dict:
        """The Dask config file's settings (read as Dask reads its own files), or a one-line ConfigError."""
        import dask

        from ..errors import ConfigError

        try:
            found = list(dask.config.collect_yaml([path]))
        except ValueError as exc:  # Dask's message: malformed YAML, or not a mapping at the top
            raise ConfigError(path, "--scheduler", path, str(exc).replace("\n", " ").strip()) from None
        return (found[0] if found else None) or {}

    @classmethod
    def _config_address(cls, path: str) -> str:
        from ..errors import ConfigError

        config = cls._config_of(path)
        address = config.get("scheduler-address")
        if not isinstance(address, str) or "://" not in address:
            raise ConfigError(
                path, "scheduler-address", address, "the Dask config file must set scheduler-address to tcp://HOST:PORT"
            )
        return address

    def _client(self):
        from distributed import Client, LocalCluster

        a = self.address
        if a == "local":
            import dask

            with dask.config.set({"distributed.worker.daemon": False}):  # cases may isolate FMUs in child processes
                self._cluster = LocalCluster(
                    n_workers=self.workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                )
            return Client(self._cluster)
        if a.endswith(".json"):
            written = _written_address(a)
            if written:
                check_tls(written, a)
                check_reachable(written)
            return _connect(written or a, lambda: Client(scheduler_file=a, timeout=connect_timeout()))
        if a.endswith((".yaml", ".yml")):
            import dask

            address = self._config_address(a)  # a mapping with scheduler-address, or a ConfigError
            self._settings.enter_context(dask.config.set(flat_config(self._config_of(a))))  # Security() reads tls.*
            check_tls(address, a)
            check_reachable(address)
            return _connect(address, lambda: Client(address, timeout=connect_timeout()))
        check_tls(a, "<command line>")
        check_reachable(a)
        return _connect(a, lambda: Client(a, timeout=connect_timeout()))

    def reach(self) -> None:
        """The scheduler answers a TCP connection (:func:`check_reachable`, with a Dask config file's
        settings): for the set-up, so a wrong or stopped one is one line before anything is written."""
        import dask

        a = self.address
        if a == "local":
            return
        if a.endswith(".json"):
            address, settings = _written_address(a), {}
        elif a.endswith((".yaml", ".yml")):
            address, settings = self._config_address(a), flat_config(self._config_of(a))
        else:
            address, settings = a, {}
        if address:
            with dask.config.set(settings):
                check_tls(address, "<command line>" if "://" in a else a)  # first: what the handshake needs
                check_reachable(address)

    def describe(self) -> str:
        return f"Dask cluster {self.address}" + (f" ({self.workers} workers)" if self.address == "local" else "")

    def run(
        self,
        cases: list[dict],
        file: str,
        on_start: OnStart,
        on_done: OnDone,
        signals: SweepSignals | None = None,
    ) -> None:
        """As :meth:`ProcessPerCase.run`; with ``signals`` the finished futures are polled every
        POLL_S (or at once when a signal comes), so an interrupt cancels the rest at the next check."""
        from distributed import as_completed

        resource_tracker.ensure_running()  # first: its start unblocks SIGINT (it ignores SIGINT itself)
        with children_immune():  # a LocalCluster's workers ignore a terminal's Ctrl-C: the driver decides
            client = self._client()
        futures: dict[Any, dict] = {}
        try:
            for case in cases:
                if signals is not None:
                    signals.check()
                fut = client.submit(run_case, case, file, key=f"case-{case['case_id']}-{uuid.uuid4().hex[:12]}")
                futures[fut] = case
                checkpoint("case-started")
                on_start(case)
            finished = as_completed(list(futures))
            while futures:
                batch = finished.next_batch(block=signals is None)
                for fut in batch:
                    case = futures.pop(fut)
                    try:
                        result = fut.result()
                    except Exception as exc:  # the worker died (KilledWorker) or the task could not run
                        if signals is not None and signals.requested:  # perhaps the same Ctrl-C
                            continue
                        result = crashed(case, f"{type(exc).__name__}: {exc}")
                    checkpoint("case-result")
                    on_done(case, result)
                if signals is not None:
                    signals.check()
                    if not batch:
                        signals.sleep(POLL_S)
        finally:
            if self._cluster is None:  # a cluster of others: stop computing what nobody will record
                for fut in futures:
                    fut.cancel()
                client.close()
            elif futures:  # ours, interrupted: its workers end with it (first: they do not log the cancellations)
                self._cluster.close()
                client.close()
            else:
                client.close()
                self._cluster.close()
            self._settings.close()
            checkpoint("shutdown")
