"""``run.json``: what a run folder holds and how it came about, replaced atomically on every change.

Keys: ``format``, ``command`` (argv), ``cwd``, ``pid``, ``kind`` (``scenario``: methods on a
scenario file; ``system``: a system file with a controller; ``signals``: a system file without
one), ``config`` (the resolved configuration) and ``config_sha256`` (of its canonical JSON),
``inputs`` (files read, with their SHA-256), ``versions`` (Python and packages), ``status``
(``running``, ``finished``, ``interrupted``, ``failed``), ``error``, ``started_utc`` /
``ended_utc``, ``methods`` (per method: its files, force and position columns, steps, error).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import sys
import time
from collections.abc import Iterable
from pathlib import Path

from . import atomic
from .folder import MANIFEST

FORMAT = "wpl-mbd run 1"
STATUSES = ("running", "finished", "interrupted", "failed")
PACKAGES = ("numpy", "scipy", "pyarrow", "pydantic", "matplotlib", "fmpy", "dartpy", "casadi", "control")


def json_safe(value):
    """``value`` with non-finite floats as the strings "inf", "-inf", "nan" (JSON has no such numbers)."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def config_hash(config) -> str:
    """SHA-256 of the canonical JSON of ``config`` (sorted keys, no spaces; see ``json_safe``)."""
    text = json.dumps(json_safe(config), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def file_hash(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def versions() -> dict[str, str | None]:
    from importlib import metadata

    from ..version import __version__

    out: dict[str, str | None] = {"wpl-mbd": __version__, "python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def status_of(error: str | None) -> str:
    """``finished`` without an error, ``interrupted`` for a signal, ``failed`` otherwise."""
    if error is None:
        return "finished"
    return "interrupted" if error.startswith("interrupted") else "failed"


class Manifest:
    """The run.json of one run folder; every change rewrites it atomically."""

    def __init__(self, folder: Path, data: dict) -> None:
        self.path, self.data = Path(folder) / MANIFEST, data

    @classmethod
    def start(
        cls,
        folder: str | os.PathLike,
        command: list[str],
        kind: str,
        config: dict,
        inputs: Iterable[str | os.PathLike] = (),
    ) -> Manifest:
        """Write run.json with status ``running``."""
        config = json_safe(config)
        data = {
            "format": FORMAT,
            "command": list(command),
            "cwd": os.getcwd(),
            "pid": os.getpid(),
            "kind": kind,
            "status": "running",
            "error": None,
            "started_utc": _now(),
            "ended_utc": None,
            "config": config,
            "config_sha256": config_hash(config),
            "inputs": {str(Path(p).resolve()): file_hash(p) for p in inputs},
            "versions": versions(),
            "executable": sys.executable,
            "methods": {},
        }
        manifest = cls(Path(folder), data)
        manifest.save()
        return manifest

    @classmethod
    def read(cls, folder: str | os.PathLike) -> Manifest:
        path = Path(folder) / MANIFEST
        return cls(Path(folder), json.loads(path.read_text(encoding="utf-8")))

    def save(self) -> None:
        atomic.write_json(self.path, self.data)

    def method(self, name: str, **fields) -> None:
        """Add or update the entry of method ``name``."""
        self.data["methods"].setdefault(name, {}).update(fields)
        self.save()

    def finish(self, error: str | None) -> None:
        """Set the final status from the run's error (None: finished)."""
        self.data.update(status=status_of(error), error=error, ended_utc=_now())
        self.save()

    @property
    def status(self) -> str:
        return self.data["status"]


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
