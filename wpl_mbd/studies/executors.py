"""Where a study's cases run: one process per case on this machine, or a Dask distributed cluster.

Both call ``on_done(case, result)`` in the driver as each case finishes, in finishing order.
A case whose process dies (a crash in an FMU, a kill) is reported as a failed case with the
exit code or the cluster's message; the other cases go on.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import uuid
from collections import deque
from multiprocessing.connection import wait
from pathlib import Path

from .case_run import run_case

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

    def run(self, cases: list[dict], file: str, on_start, on_done) -> None:
        pending = deque(cases)
        running: dict = {}  # connection -> (process, case)
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    case = pending.popleft()
                    recv, send = self.ctx.Pipe(duplex=False)
                    # not daemonic: a case may start processes of its own (isolated FMUs)
                    proc = self.ctx.Process(target=_child, args=(case, file, send), name=f"case-{case['case_id']}")
                    proc.start()
                    send.close()
                    running[recv] = (proc, case)
                    on_start(case)
                for conn in wait(list(running)):
                    proc, case = running.pop(conn)
                    try:
                        result = conn.recv()
                    except (EOFError, OSError):
                        proc.join()
                        code = proc.exitcode
                        how = (
                            f"signal {signal.Signals(-code).name}"
                            if code is not None and code < 0
                            else f"exit code {code}"
                        )
                        result = crashed(case, f"the case's process died without a result ({how})")
                    conn.close()
                    proc.join()
                    on_done(case, result)
        finally:
            for proc, _ in running.values():  # interrupted: unfinished cases are not recorded
                proc.terminate()
            for proc, _ in running.values():
                proc.join()


class DaskCluster:
    """A Dask distributed cluster: ``local`` (a LocalCluster of ``workers``), ``tcp://host:port``,
    a scheduler file (``.json``, from ``dask scheduler --scheduler-file``) or a Dask config file
    (``.yaml``, with ``scheduler-address``)."""

    def __init__(self, address: str, workers: int | None = None) -> None:
        from ..errors import ConfigError

        self.address, self.workers, self._cluster = address, workers, None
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
    def _config_address(path: str) -> str:
        import yaml

        from ..errors import ConfigError

        config = yaml.safe_load(Path(path).read_text()) or {}
        address = config.get("scheduler-address") if isinstance(config, dict) else None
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
            return Client(scheduler_file=a)
        if a.endswith((".yaml", ".yml")):
            return Client(self._config_address(a))
        return Client(a)

    def describe(self) -> str:
        return f"Dask cluster {self.address}" + (f" ({self.workers} workers)" if self.address == "local" else "")

    def run(self, cases: list[dict], file: str, on_start, on_done) -> None:
        from distributed import as_completed

        client = self._client()
        futures = {}
        try:
            for case in cases:
                fut = client.submit(run_case, case, file, key=f"case-{case['case_id']}-{uuid.uuid4().hex[:12]}")
                futures[fut] = case
                on_start(case)
            for fut in as_completed(list(futures)):
                case = futures.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:  # the worker died (KilledWorker) or the task could not run
                    result = crashed(case, f"{type(exc).__name__}: {exc}")
                on_done(case, result)
        finally:
            for fut in futures:
                fut.cancel()
            client.close()
            if self._cluster is not None:
                self._cluster.close()
