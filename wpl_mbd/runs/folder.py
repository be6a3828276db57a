"""An output folder that belongs to one run: checked, locked, cleared only on request.

``RunFolder.claim`` does, before any work: the path is a folder or can be made one; a lock
(``fcntl.flock`` on ``.wpl-mbd.lock``, holding the owner's pid, command and start time) so a
second run into the same folder is refused with a message naming the first; room on the disk
for the estimated output; and the folder is empty, or holds a previous run's files that the
caller asked to replace (``overwrite``: ``--overwrite``; ``replace_previous``: a command
re-run into its own default folder). The kernel drops the lock when the owner dies, even by
SIGKILL, so a killed run leaves no stale lock; its ``run.json`` still says ``running``.
"""

from __future__ import annotations

import errno
import fcntl
import fnmatch
import json
import os
import shutil
import time
from pathlib import Path

from ..errors import OutputError

LOCK = ".wpl-mbd.lock"
MANIFEST = "run.json"
#: Names a wpl-mbd run writes into its folder (a folder holding only these is a run folder).
RUN_FILES = (
    MANIFEST,
    LOCK,
    "metrics.json",
    "timeseries*.csv",
    "timeseries*.csv.unflushed",
    "iterations-*.jsonl",
    "fig*.png",
    "comparison.md",
    "table2-periods.md",
    "users.md",
    "user-*",
    ".*.tmp*",
)


def is_run_file(name: str) -> bool:
    return any(fnmatch.fnmatchcase(name, pattern) for pattern in RUN_FILES)


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000:
            return f"{n:.0f} B" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


class RunFolder:
    """A locked output folder; release it with :meth:`release` (or use it as a context manager)."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd  # None once released
        self.replaced: list[str] = []  # entries cleared by claim (overwrite / replace_previous)

    # ------------------------------------------------------------------ claiming
    @classmethod
    def claim(
        cls,
        path: str | os.PathLike,
        command: list[str],
        *,
        overwrite: bool = False,
        replace_previous: bool = False,
        estimate_bytes: int = 0,
    ) -> RunFolder:
        """Check and lock ``path`` for a run of ``command``; raises OutputError (one line) when it cannot be used."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise OutputError(f"output folder {path} is a file, not a folder: choose a folder (--out DIR)")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create output folder {path}: {exc.strerror or exc}") from exc
        folder = cls(path, cls._lock(path, command))
        try:
            folder._check_room(estimate_bytes)
            folder._check_contents(overwrite, replace_previous)
        except BaseException:
            folder.release()
            raise
        return folder

    @classmethod
    def lock_existing(cls, path: str | os.PathLike, command: list[str]) -> RunFolder:
        """Lock an existing run folder (to rebuild its results); refused while its run is alive."""
        path = Path(path)
        if not (path / MANIFEST).is_file():
            what = (
                "no such folder"
                if not path.exists()
                else "not a folder"
                if not path.is_dir()
                else f"no {MANIFEST} in it"
            )
            raise OutputError(f"{path}: not a wpl-mbd run folder ({what})")
        return cls(path, cls._lock(path, command))

    @staticmethod
    def _lock(path: Path, command: list[str]) -> int:
        lock = path / LOCK
        for _ in range(10):  # retry when the file we locked was removed by its releasing owner
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise OutputError(
                    f"output folder {path} is not writable: cannot create {LOCK}: {exc.strerror or exc}"
                ) from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_holder(fd)
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EACCES):
                    raise OutputError(
                        f"output folder {path} is in use by another run: {holder}; wait for it to "
                        f"end or choose another --out"
                    ) from None
                raise OutputError(f"cannot lock output folder {path}: {exc.strerror or exc}") from exc
            try:
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            info = {"pid": os.getpid(), "command": command, "started_utc": _now()}
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
            except OSError as exc:
                os.close(fd)
                raise OutputError(f"output folder {path} is not writable: {exc.strerror or exc}") from exc
            return fd
        raise OutputError(f"cannot lock output folder {path}: its lock file keeps being replaced")

    def _check_room(self, estimate_bytes: int) -> None:
        free = shutil.disk_usage(self.path).free
        if estimate_bytes > free:
            raise OutputError(
                f"output folder {self.path}: the run may write up to {_size(estimate_bytes)} "
                f"(estimate) but only {_size(free)} are free on its disk; free some space or "
                f"choose another --out"
            )

    def _check_contents(self, overwrite: bool, replace_previous: bool) -> None:
        entries = sorted(e for e in os.listdir(self.path) if e != LOCK)
        if not entries:
            return
        ours = (self.path / MANIFEST).is_file() or all(is_run_file(e) for e in entries)
        if ours and (overwrite or replace_previous):
            for entry in entries:
                target = self.path / entry
                try:
                    if target.is_dir() and not target.is_symlink():
                        shutil.rmtree(target)
                    else:
                        target.unlink()
                except OSError as exc:
                    raise OutputError(
                        f"cannot clear output folder {self.path}: {entry}: {exc.strerror or exc}"
                    ) from exc
            self.replaced = entries
            return
        shown = ", ".join(entries[:3]) + (f" and {len(entries) - 3} more" if len(entries) > 3 else "")
        if not ours:
            raise OutputError(
                f"output folder {self.path} holds files that are not a wpl-mbd run's ({shown}); "
                f"wpl-mbd does not delete them, even with --overwrite: choose another --out"
            )
        raise OutputError(
            f"output folder {self.path} holds another run's files ({previous_run(self.path)}; "
            f"{shown}); --overwrite clears it first, or choose another --out"
        )

    # ------------------------------------------------------------------ use
    def file(self, name: str) -> Path:
        return self.path / name

    def release(self) -> None:
        """Remove the lock file and unlock (safe to call twice)."""
        if self._fd is None:
            return
        try:
            os.unlink(self.path / LOCK)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _read_holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 65536, 0).decode() or "{}")
    except (OSError, ValueError):
        info = {}
    cmd = " ".join(info.get("command") or ["?"])
    return f"pid {info.get('pid', '?')}, `{cmd}`, started {info.get('started_utc', '?')}"


def previous_run(path: Path) -> str:
    """A short description of the run recorded in ``path/run.json``."""
    try:
        m = json.loads((path / MANIFEST).read_text())
    except (OSError, ValueError):
        return "no run.json"
    status = m.get("status", "?")
    if status == "running":
        status = "running when its process ended (killed or crashed; `wpl-mbd report` rebuilds its results)"
    return f"`{' '.join(m.get('command') or ['?'])}`, started {m.get('started_utc', '?')}, status {status}"


def check_writable_dir(path: Path, what: str = "output folder") -> None:
    """``path`` is a folder we can write in (made if missing); OutputError (one line) otherwise."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {path}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = _probe(path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot write there: {exc.strerror or exc}") from exc


def check_writable_file(path: Path, what: str = "output file") -> None:
    """``path`` can be written (a file or nothing yet, in a writable folder); OutputError otherwise."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a folder; give the path of the file to write")
    if path.parent.exists() and not path.parent.is_dir():
        raise OutputError(f"{what} {path}: {path.parent} is a file, not a folder")
    check_writable_dir(path.parent, f"{what} {path}: folder")


def _probe(path: Path):
    import tempfile

    return tempfile.mkstemp(dir=path, prefix=".wpl-mbd-probe-")
