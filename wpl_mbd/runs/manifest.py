"""``run.json``: what a run folder holds and how it came about, replaced atomically on every change.

Keys: ``format``, ``command`` (argv), ``cwd``, ``pid``, ``kind`` (``scenario``: methods on a
scenario file; ``system``: a system file with a controller; ``signals``: a system file without
one), ``config`` (the resolved configuration) and ``config_sha256`` (of its canonical JSON),
``inputs`` (files read, with their SHA-256), ``versions`` (Python and packages), ``status``
(``running``, ``finished``, ``interrupted``, ``failed``), ``error``, ``started_utc`` /
``ended_utc``, ``methods`` (per method: its files, force and position columns, steps, error),
``files`` (every file the run wrote, relative to the folder, each listed before it is written, so a
killed run's list is whole too: what ``--overwrite`` may remove) and at the end ``outputs``.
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

from ..errors import OutputError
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
        files: Iterable[str] = (),
    ) -> Manifest:
        """Write run.json with status ``running``; ``files``: those listed as the run's so far."""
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
            "files": _unique([MANIFEST, *files]),
        }
        manifest = cls(Path(folder), data)
        manifest.save()
        return manifest

    @classmethod
    def read(cls, folder: str | os.PathLike) -> Manifest:
        path = Path(folder) / MANIFEST
        return cls(Path(folder), json.loads(path.read_text(encoding="utf-8")))

    @classmethod
    def load(cls, folder: str | os.PathLike) -> Manifest:
        """The run.json of ``folder``, checked to be a wpl-mbd run's (OutputError, one line, otherwise)."""
        path = Path(folder) / MANIFEST
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise OutputError(f"cannot read {path}: {exc.strerror or exc}") from exc
        try:
            data = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise OutputError(f"{path}: not a wpl-mbd run.json (not UTF-8 text)") from None
        except RecursionError:
            raise OutputError(f"{path}: not a wpl-mbd run.json (JSON nested too deeply)") from None
        except ValueError as exc:
            what = "empty" if not raw.strip() else f"not JSON, e.g. cut: {exc}"
            raise OutputError(f"{path}: not a wpl-mbd run.json ({what})") from None
        problem = manifest_problem(data)
        if problem is not None:
            raise OutputError(f"{path}: not a wpl-mbd run.json ({problem})")
        try:
            listed_files(data)
        except ValueError as exc:
            raise OutputError(f"{path}: lists {exc}, a path outside its folder") from None
        return cls(Path(folder), data)

    def resume(self, command: list[str]) -> None:
        """The run goes on (a study resumed): status ``running`` again, for ``command`` in this process."""
        sessions = int(self.data.get("sessions") or 1) + 1
        self.data.update(
            status="running", error=None, ended_utc=None, command=list(command), pid=os.getpid(), sessions=sessions
        )
        self.data["files"] = _unique([MANIFEST, *sorted(listed_files(self.data))])
        self.save()

    def save(self) -> None:
        atomic.write_json(self.path, self.data)

    @property
    def files(self) -> list[str]:
        return self.data.setdefault("files", [MANIFEST])

    def own(self, names: Iterable[str]) -> None:
        """List ``names`` (relative to the folder) as the run's; run.json is rewritten when one is new."""
        files = self.files
        known = set(files)
        new = [n for n in _unique(names) if n not in known]
        if new:
            files.extend(new)
            self.save()

    def disown(self, names: Iterable[str]) -> None:
        """No longer list ``names`` (e.g. a staging folder emptied into place)."""
        gone = set(names)
        if gone & set(self.files):
            self.data["files"] = [n for n in self.files if n not in gone]
            self.save()

    def method(self, name: str, **fields) -> None:
        """Add or update the entry of method ``name``."""
        self.data["methods"].setdefault(name, {}).update(fields)
        self.save()

    def finish(self, error: str | None) -> None:
        """Set the final status from the run's error (None: finished); the ``.unflushed`` files the run
        removed as it ended are no longer listed."""
        folder = self.path.parent
        self.data["files"] = [f for f in self.files if not f.endswith(".unflushed") or (folder / f).exists()]
        self.data.update(status=status_of(error), error=error, ended_utc=_now())
        self.save()

    @property
    def status(self) -> str:
        return self.data["status"]


def _unique(names: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(names))


def _safe(name: object) -> bool:
    """A relative path inside the folder: no ``..``, not absolute, not empty."""
    if not isinstance(name, str) or not name or "\0" in name or name.startswith("/"):
        return False
    parts = [p for p in name.rstrip("/").split("/")]
    return bool(parts) and all(p not in ("", ".", "..") for p in parts)


def manifest_problem(data) -> str | None:
    """Why ``data`` (a parsed run.json) is not a wpl-mbd run's, or None when it is."""
    if not isinstance(data, dict):
        return f"a JSON {type(data).__name__}, not an object"
    if data.get("format") != FORMAT:
        return f'no "format": "{FORMAT}"'
    if not isinstance(data.get("command"), list):
        return '"command" is not a list'
    if data.get("status") not in STATUSES:
        return f'"status" is not one of {", ".join(STATUSES)}'
    if not isinstance(data.get("kind"), str):
        return '"kind" is not a string'
    methods = data.get("methods")
    if not isinstance(methods, dict) or not all(isinstance(m, dict) for m in methods.values()):
        return '"methods" is not an object of objects'
    files = data.get("files", [])
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return '"files" is not a list of paths'
    return None


def listed_files(data: dict) -> list[str]:
    """The files a run.json lists as its run's (run.json included); ValueError naming a path outside the
    folder. A run.json written before ``files`` existed: its methods' files and its ``outputs``."""
    if "files" in data:
        names = list(data["files"])
    else:
        names = [str(n) for n in data.get("outputs") or []]
        for entry in (data.get("methods") or {}).values():
            for key in ("timeseries", "iterations"):
                if isinstance(entry.get(key), str):
                    names.append(entry[key])
            if isinstance(entry.get("timeseries"), str):
                names.append(entry["timeseries"] + ".unflushed")
    for entry in (data.get("methods") or {}).values():
        for key in ("timeseries", "iterations"):
            if key in entry and not (_safe(entry[key]) and "/" not in entry[key]):
                raise ValueError(f"{entry[key]!r} (methods ... {key})")
    for name in names:
        if not _safe(name):
            raise ValueError(repr(name))
    return _unique([MANIFEST, *names])


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
