"""An output folder that belongs to one run: checked, locked, and cleared only of the run's own files.

``RunFolder.claim`` does, before any work: the path is a folder or can be made one; a lock
(``fcntl.flock`` on ``.wpl-mbd.lock``, holding the owner's pid, command and start time) so a
second run into the same folder is refused with a message naming the first; room on the disk
for the estimated output; and the folder is empty, or holds only what a previous run's
``run.json`` lists as its own (``files``), which is removed when the caller asks for it
(``overwrite``: ``--overwrite``; ``replace_previous``: the same command re-run into its own
default folder) or kept when the caller takes the run up again (``resume``: a study). Any
other file (a ``notes.txt``, another tool's ``run.json``) makes the claim refuse, naming it:
nothing is ever deleted that a run of ours did not list before writing it. The kernel drops the
lock when the owner dies, even by SIGKILL, so a killed run leaves no stale lock; its
``run.json`` still says ``running`` and lists every file the run had started.

Every file a run writes is listed first (:meth:`RunFolder.own`, or :func:`note_written` from
the writers: ``runs.atomic``, the time-series and JSON-lines streams), so a killed run's
``run.json`` lists its files too. The lock file also holds a reserve of disk space
(``RESERVE_BYTES``, allocated): when a write finds the disk full, the reserve is given back
(:func:`note_disk_full`) so that ``run.json``, ``metrics.json`` and the figures of what was
recorded can still be written.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import resource
import shutil
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

from ..errors import OutputError

if TYPE_CHECKING:
    from .manifest import Manifest

LOCK = ".wpl-mbd.lock"
MANIFEST = "run.json"
#: The previous run's run.json while its files are being removed (a kill then leaves the list).
CLEARING = ".wpl-mbd.clearing"
STAGING = ".wpl-mbd-staging-"
#: Disk space held in the lock file while a run goes, given back when a write finds the disk full.
RESERVE_BYTES = 2_000_000
_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)

_active: dict[Path, RunFolder] = {}  # folders claimed by this process, by resolved path
_active_lock = threading.Lock()


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000:
            return f"{n:.0f} B" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def _shown(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


def command_key(command: Iterable[str] | None) -> str:
    """The command of an argv, without its arguments: ``simulate``, ``hil run``, ``sweep``, ..."""
    words = [str(w) for w in (command or [])][1:]
    if not words:
        return ""
    return " ".join(words[:2]) if words[0] == "hil" else words[0]


class RunFolder:
    """A locked output folder; release it with :meth:`release` (or use it as a context manager)."""

    def __init__(self, path: Path, fd: int, lock_bytes: int = 0, command: list[str] | None = None) -> None:
        self.path = path
        self.command = list(command or [])
        self._abs = Path(os.path.abspath(path))
        self._fd: int | None = fd  # None once released
        self._lock_bytes = lock_bytes  # the lock's text; the reserve is allocated after it
        self._reserved = 0
        self._pid = os.getpid()
        self._own_lock = threading.Lock()
        self.replaced: list[str] = []  # files removed by claim (overwrite / replace_previous)
        self.previous: dict | None = None  # the previous run's run.json, when taken up again (resume)
        self.manifest: Any = None  # the run's Manifest once started (runs.manifest)
        self._pending: list[str] = []  # files listed before the manifest exists
        self.disk_full: str | None = None  # the file whose write first found the disk full
        self.created: list[Path] = []  # folders the claim made (removed again by abandon() if left empty)
        self._to_clear: tuple[list[str], list[str]] | None = None  # the previous run's files, removed by start()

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
        resume: Callable[[dict], bool] | None = None,
        legacy: Callable[[list[str]], dict | None] | None = None,
        reserve_bytes: int = RESERVE_BYTES,
    ) -> RunFolder:
        """Check and lock ``path`` for a run of ``command``; raises OutputError (one line) when it cannot be used.

        ``resume(previous run.json)``: True keeps the previous run's files (the caller goes on with
        them; ``self.previous``). ``legacy(files)``: for a folder without run.json, the run.json
        its files would have had (a folder written before run.json listed files), or None."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise OutputError(f"output folder {path} is a file, not a folder: choose a folder (--out DIR)")
        created = _missing_parents(path)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create output folder {path}: {exc.strerror or exc}") from exc
        fd, n = cls._lock(path, command)
        folder = cls(path, fd, n, command)
        folder.created = created
        try:
            folder.check_room(estimate_bytes)
            folder._check_contents(overwrite, replace_previous, None if overwrite else resume, legacy)
            folder._reserve(reserve_bytes)
        except BaseException:
            folder.abandon()
            raise
        folder._activate()
        return folder

    @classmethod
    def lock_existing(cls, path: str | os.PathLike, command: list[str]) -> RunFolder:
        """Lock an existing run folder (to rebuild its results); refused while its run is alive.

        Its run.json must be a wpl-mbd run's (OutputError naming what is wrong otherwise); files
        written meanwhile are listed in it."""
        from .manifest import Manifest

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
        Manifest.load(path)  # before the lock: a foreign folder gets no lock file
        fd, n = cls._lock(path, command)
        folder = cls(path, fd, n, command)
        try:
            folder.manifest = Manifest.load(path)  # again, now that no run of ours can change it
        except BaseException:
            folder.release()
            raise
        folder._activate()
        return folder

    @staticmethod
    def _lock(path: Path, command: list[str]) -> tuple[int, int]:
        return _lock_file(path / LOCK, f"output folder {path}", command)

    def check_room(self, estimate_bytes: int) -> None:
        """OutputError (one line) when the disk has less free space than ``estimate_bytes``."""
        free = shutil.disk_usage(self.path).free
        if estimate_bytes > free:
            raise OutputError(
                f"output folder {self.path}: the run may write up to {_size(estimate_bytes)} "
                f"(estimate) but only {_size(free)} are free on its disk; free some space or "
                f"choose another --out"
            )

    def _check_contents(
        self,
        overwrite: bool,
        replace_previous: bool,
        resume: Callable[[dict], bool] | None,
        legacy: Callable[[list[str]], dict | None] | None,
    ) -> None:
        from .manifest import listed_files, manifest_problem

        files, dirs = _entries(self.path)
        if not files:
            return
        source = MANIFEST if MANIFEST in files else CLEARING if CLEARING in files else None
        previous: dict | None = None
        if source is not None:
            try:
                previous = json.loads((self.path / source).read_text(encoding="utf-8"))
                problem = manifest_problem(previous)
            except (OSError, ValueError) as exc:  # UnicodeDecodeError is a ValueError
                problem = f"unreadable: {getattr(exc, 'strerror', None) or exc}"
            if problem is not None:
                others = [f for f in files if f != source]
                beside = f", beside {_shown(others)}" if others else ""
                raise OutputError(
                    f"output folder {self.path}: its {source} is not a wpl-mbd run's ({problem}){beside}; "
                    f"wpl-mbd deletes nothing there, even with --overwrite: choose another --out"
                )
        elif legacy is not None:
            previous = legacy(files)
        if previous is None:
            raise OutputError(
                f"output folder {self.path} holds files that are not a wpl-mbd run's ({_shown(files)}); "
                f"wpl-mbd does not delete them, even with --overwrite: choose another --out"
            )
        try:
            listed = listed_files(previous)
        except ValueError as exc:
            raise OutputError(
                f"output folder {self.path}: its {source or MANIFEST} lists {exc}, a path outside the folder; "
                f"wpl-mbd deletes nothing there: remove its files yourself or choose another --out"
            ) from None
        owned = Ownership(listed)
        foreign = [f for f in files if not owned(f)]
        if foreign:
            raise OutputError(
                f"output folder {self.path} holds files that are not its run's ({_shown(foreign)}); wpl-mbd "
                f"deletes only the files a run.json lists as its run's, so not even --overwrite clears it: "
                f"move them or choose another --out"
            )
        if resume is not None and source != CLEARING and resume(previous):
            self.previous = previous  # taken up again
            return
        same = source is not None and command_key(previous.get("command")) == command_key(self.command)
        if not (overwrite or (replace_previous and same)):
            raise OutputError(
                f"output folder {self.path} holds another run's files ({previous_run(self.path, previous)}; "
                f"{_shown(files)}); --overwrite clears it first, or choose another --out"
            )
        self._to_clear = (files, dirs)  # by start(): a run that ends before it starts (a bad file) removes nothing

    def _clear(self, files: list[str], dirs: list[str]) -> None:
        """Remove the previous run's files (all listed: checked by the caller), run.json last."""
        if MANIFEST in files:  # from here on a kill leaves CLEARING, which still lists what is left
            try:
                os.replace(self.path / MANIFEST, self.path / CLEARING)
            except OSError as exc:
                raise OutputError(f"cannot clear output folder {self.path}: {MANIFEST}: {exc.strerror or exc}") from exc
        removed = []
        for name in sorted(f for f in files if f not in (MANIFEST, CLEARING)):
            try:
                os.unlink(self.path / name)
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise OutputError(f"cannot clear output folder {self.path}: {name}: {exc.strerror or exc}") from exc
            removed.append(name)
        emptied = [d for d in dirs if any(r.startswith(d + "/") for r in removed)]
        for d in sorted(emptied, key=lambda d: d.count("/"), reverse=True):  # folders that held its files only
            try:
                os.rmdir(self.path / d)
            except OSError:
                pass  # not empty (a user's folder inside): kept
        try:
            os.unlink(self.path / CLEARING)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise OutputError(f"cannot clear output folder {self.path}: {CLEARING}: {exc.strerror or exc}") from exc
        self.replaced = sorted(set(removed) | ({MANIFEST, CLEARING} & set(files)))

    def _reserve(self, nbytes: int) -> None:
        """Allocate up to ``nbytes`` in the lock file (less on a small disk or under a file size limit)."""
        assert self._fd is not None
        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        n = min(nbytes, shutil.disk_usage(self.path).free // 4)
        if soft != resource.RLIM_INFINITY:
            n = min(n, soft // 2 - self._lock_bytes)
        if n <= 0:
            return
        try:
            os.posix_fallocate(self._fd, self._lock_bytes, n)
            self._reserved = n
        except OSError:
            try:
                os.ftruncate(self._fd, self._lock_bytes)
            except OSError:
                pass

    def free_reserve(self) -> bool:
        """Give the reserved space back to the disk; whether there was any."""
        if self._fd is None or not self._reserved:
            return False
        try:
            os.ftruncate(self._fd, self._lock_bytes)
        except OSError:
            return False
        self._reserved = 0
        return True

    # ------------------------------------------------------------------ the run's files
    def start(self, kind: str, config: dict, inputs: Iterable[str | os.PathLike] = ()):
        """Remove the previous run's files when the claim is to replace them, then write run.json (status
        ``running``, listing the files listed so far); the Manifest."""
        from .manifest import Manifest

        with self._own_lock:
            if self._to_clear is not None:
                self._clear(*self._to_clear)
                self._to_clear = None
            self.manifest = Manifest.start(self.path, self.command, kind, config, inputs, files=self._pending)
            self._pending = []
        return self.manifest

    def own(self, *paths: str | os.PathLike) -> None:
        """List ``paths`` (inside the folder; relative to it or not; a folder as ``name/``) in run.json as
        the run's own, before they are written. Only in the process that claimed the folder."""
        if os.getpid() != self._pid or self._fd is None:
            return
        names = []
        for p in paths:
            name = self.relative(p)
            if name is not None and name != MANIFEST:
                names.append(name)
        if not names:
            return
        with self._own_lock:
            if self.manifest is None:
                self._pending.extend(n for n in names if n not in self._pending)
            else:
                self.manifest.own(names)

    def relative(self, p: str | os.PathLike) -> str | None:
        """``p`` relative to the folder (POSIX, a trailing ``/`` kept), or None when it is outside. A relative
        ``str`` is a name in the folder; a relative Path is relative to the working directory."""
        text = os.fspath(p)
        path = self.path / text if isinstance(p, str) and not os.path.isabs(p) else Path(text)  # str: in the folder
        name = Path(os.path.relpath(os.path.abspath(path), self._abs)).as_posix()
        if name in ("", ".") or ".." in PurePosixPath(name).parts:
            return None
        return name + "/" if text.endswith("/") else name

    @contextmanager
    def staging(self) -> Iterator[Path]:
        """A folder inside this one (listed as the run's) for a writer that does not list its files: on
        leaving, each file written there is listed and moved into place (whatever the block raised)."""
        name = f"{STAGING}{os.getpid()}"
        self.own(name + "/")
        stage = self.path / name
        stage.mkdir(exist_ok=True)
        try:
            yield stage
        finally:
            self._unstage(stage)
            if self.manifest is not None:
                self.manifest.disown([name + "/"])

    def _unstage(self, stage: Path) -> None:
        moved = []
        for root, _, names in os.walk(stage):
            for n in names:
                src = Path(root) / n
                moved.append((src, self.path / src.relative_to(stage)))
        self.own(*(dst for _, dst in moved))
        try:
            for src, dst in moved:
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
            for root, _, _ in sorted(os.walk(stage), key=lambda w: -len(w[0])):
                os.rmdir(root)
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from exc

    def file(self, name: str) -> Path:
        return self.path / name

    # ------------------------------------------------------------------ ending
    def release(self) -> None:
        """Remove the lock file (and with it the reserve) and unlock (safe to call twice)."""
        if self._fd is None:
            return
        with _active_lock:
            if _active.get(self._key()) is self:
                del _active[self._key()]
        try:
            os.unlink(self.path / LOCK)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def abandon(self) -> None:
        """Release, and remove the folders the claim made if nothing was written into them."""
        self.release()
        for d in self.created:
            try:
                os.rmdir(d)
            except OSError:
                break

    def _key(self) -> Path:
        return self._abs

    def _activate(self) -> None:
        with _active_lock:
            _active[self._key()] = self

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


class Ownership:
    """Whether a file (relative path) belongs to a run whose run.json lists ``listed``: a listed file, a
    file under a listed folder (``name/``), run.json, the clearing list, or a temporary file of an
    atomic write of one of them (``.<name>.<anything>tmp<anything>`` beside it)."""

    def __init__(self, listed: Iterable[str]) -> None:
        self.files = {n for n in listed if not n.endswith("/")} | {MANIFEST, CLEARING}
        self.folders = tuple(n for n in listed if n.endswith("/"))
        self._names: dict[str, set[str]] = {}
        for n in self.files:
            parent, _, base = n.rpartition("/")
            self._names.setdefault(parent, set()).add(base)

    def __call__(self, name: str) -> bool:
        if name in self.files or name.startswith(self.folders):
            return True
        parent, _, base = name.rpartition("/")
        if not base.startswith("."):
            return False
        for listed in self._names.get(parent, ()):
            if re.fullmatch(rf"\.{re.escape(listed)}\..*tmp.*", base):
                return True
        return False


def _entries(path: Path) -> tuple[list[str], list[str]]:
    """Every file (symbolic links included, never followed) under ``path``, relative, sorted; and every folder.
    The lock file is left out; a folder that cannot be read counts as a file (never cleared)."""
    files, dirs = [], []

    def unreadable(exc: OSError) -> None:
        if exc.filename and os.path.abspath(exc.filename) != os.path.abspath(path):
            files.append(Path(os.path.relpath(exc.filename, path)).as_posix())

    for root, dirnames, filenames in os.walk(path, onerror=unreadable):
        rel = Path(root).relative_to(path)
        for d in list(dirnames):
            if os.path.islink(os.path.join(root, d)):
                dirnames.remove(d)
                files.append((rel / d).as_posix())
            else:
                dirs.append((rel / d).as_posix())
        files.extend((rel / f).as_posix() for f in filenames)
    return sorted(f for f in files if f != LOCK), dirs


def _missing_parents(path: Path) -> list[Path]:
    """The folders ``mkdir(parents=True)`` would make, deepest first."""
    out = []
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        out.append(p)
        p = p.parent
    return out


def _lock_file(lock: Path, what: str, command: list[str]) -> tuple[int, int]:
    """An exclusive ``flock`` on ``lock`` (made if missing) holding our pid and command: its fd and the
    length of that text; OutputError naming the holder when another process has it."""
    for _ in range(10):  # retry when the file we locked was removed by its releasing owner
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputError(f"{what} is not writable: cannot create {lock.name}: {exc.strerror or exc}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _read_holder(fd)
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise OutputError(
                    f"{what} is in use by another run: {holder}; wait for it to end or choose another --out"
                ) from None
            raise OutputError(f"cannot lock {what}: {exc.strerror or exc}") from exc
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        info = (json.dumps({"pid": os.getpid(), "command": command, "started_utc": _now()}) + "\n").encode()
        try:
            os.ftruncate(fd, 0)  # also gives back a killed owner's reserve
            os.pwrite(fd, info, 0)
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"{what} is not writable: {exc.strerror or exc}") from exc
        return fd, len(info)
    raise OutputError(f"cannot lock {what}: its lock file keeps being replaced")


def run_failure(exc: BaseException) -> str:
    from ..assembly.run import failure_text
    from ..errors import WplError

    return str(exc) if isinstance(exc, WplError) else failure_text(exc)


def say_cleared(folder: RunFolder) -> None:
    """One line on stderr when the claim removed a previous run's files."""
    if folder.replaced:
        print(
            f"wpl-mbd: cleared {folder.path} ({len(folder.replaced)} files its previous run's {MANIFEST} listed)",
            file=sys.stderr,
        )


@contextmanager
def finishing(folder: RunFolder, manifest: Manifest) -> Iterator[RunFolder]:
    """The block of a started run: when it ends, ``manifest`` gets the final status (``finished``; or
    the exception, recorded as the run's failure or interruption and raised again), then ``folder``
    is released."""
    try:
        yield folder
    except BaseException as exc:
        try:
            manifest.finish(run_failure(exc))
        except OutputError:
            pass
        raise
    else:
        manifest.finish(None)
    finally:
        folder.release()


def start_claimed(
    path: str | os.PathLike,
    command: list[str],
    kind: str,
    config: dict,
    *,
    inputs: Iterable[str | os.PathLike] = (),
    overwrite: bool = False,
    replace_previous: bool = False,
    estimate_bytes: int = 0,
) -> tuple[RunFolder, Manifest]:
    """Claim ``path`` (:meth:`RunFolder.claim`) and start the run in it (run.json ``running``); a failure
    to start releases the folder."""
    folder = RunFolder.claim(
        path, command, overwrite=overwrite, replace_previous=replace_previous, estimate_bytes=estimate_bytes
    )
    try:
        manifest = folder.start(kind, config, inputs)
        say_cleared(folder)
    except BaseException:
        folder.release()
        raise
    return folder, manifest


@contextmanager
def claimed_run(
    path: str | os.PathLike, command: list[str], kind: str, config: dict, **options: Any
) -> Iterator[RunFolder]:
    """A command's run into ``path``, start to end: :func:`start_claimed` (``options`` are its keyword
    options), then :func:`finishing`."""
    folder, manifest = start_claimed(path, command, kind, config, **options)
    with finishing(folder, manifest):
        yield folder


class RunFile:
    """One output file (``export-ssp``'s) that belongs to one run: its folder checked, a lock beside it
    (``.<name>.wpl-mbd.lock``), room for it, and an existing file replaced only when it is one of ours
    (``ours(path)`` gives None, else why not) and the caller asks (``overwrite`` / ``replace_previous``)."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    @classmethod
    def claim(
        cls,
        path: str | os.PathLike,
        command: list[str],
        ours: Callable[[Path], str | None],
        what: str,
        *,
        overwrite: bool = False,
        replace_previous: bool = False,
        estimate_bytes: int = 0,
    ) -> RunFile:
        path = Path(path)
        check_writable_file(path, "--out")
        fd, _ = _lock_file(path.parent / f".{path.name}.wpl-mbd.lock", f"--out {path}", command)
        claimed = cls(path, fd)
        try:
            claimed.check_room(estimate_bytes)
            if path.exists() or path.is_symlink():
                why = None if path.is_file() and not path.is_symlink() else "not a regular file"
                why = why or ours(path)
                if why is not None:
                    raise OutputError(
                        f"--out {path}: an existing file that is not a wpl-mbd {what} ({why}); wpl-mbd does not "
                        f"replace it, even with --overwrite: choose another --out"
                    )
                if not (overwrite or replace_previous):
                    raise OutputError(
                        f"--out {path}: holds an earlier {what}; --overwrite replaces it, or choose another --out"
                    )
        except BaseException:
            claimed.release()
            raise
        return claimed

    def check_room(self, estimate_bytes: int) -> None:
        """OutputError (one line) when the disk has less free space than ``estimate_bytes``."""
        free = shutil.disk_usage(self.path.parent).free
        if estimate_bytes > free:
            raise OutputError(
                f"--out {self.path}: it may take up to {_size(estimate_bytes)} (estimate) but only {_size(free)} "
                f"are free on its disk; free some space or choose another --out"
            )

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.path.parent / f".{self.path.name}.wpl-mbd.lock")
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> RunFile:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


# ---------------------------------------------------------------------- the writers' hooks
def owner_of(path: str | os.PathLike) -> RunFolder | None:
    """The folder claimed by this process that ``path`` is in (the innermost), if any."""
    if not _active:
        return None
    p = Path(os.path.abspath(path))
    with _active_lock:
        for parent in (p, *p.parents):
            folder = _active.get(parent)
            if folder is not None:
                return folder
    return None


def note_written(*paths: str | os.PathLike, growing: bool = False) -> None:
    """List ``paths`` in the run.json of the claimed folder they are in, before they are written.

    ``growing``: a file that grows as the run goes (a time series): refused (OutputError) once a write
    in that folder has found the disk full, so that the room left goes to the results."""
    if not paths:
        return
    folder = owner_of(paths[0])
    if folder is None:
        return
    if growing and folder.disk_full is not None:
        raise OutputError(
            f"cannot write {paths[0]}: the disk filled up earlier in this run (writing {folder.disk_full}); "
            f"not started, to keep the room left for the results"
        )
    folder.own(*(Path(p) for p in paths))


def note_disk_full(path: str | os.PathLike, exc: BaseException | None) -> bool:
    """A write of ``path`` failed with ``exc``: on a full disk, note it and give back the reserve of the
    claimed folder ``path`` is in; whether space was given back (a retry may then succeed)."""
    if not isinstance(exc, OSError) or exc.errno not in _DISK_FULL:
        return False
    folder = owner_of(path)
    if folder is None:
        return False
    if folder.disk_full is None:
        folder.disk_full = str(path)
    return folder.free_reserve()


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 65536, 0).split(b"\n", 1)[0].decode()
        info = json.loads(text or "{}")
        if not isinstance(info, dict):
            info = {}
    except (OSError, ValueError):
        info = {}
    cmd = " ".join(str(c) for c in info.get("command") or ["?"])
    return f"pid {info.get('pid', '?')}, `{cmd}`, started {info.get('started_utc', '?')}"


def previous_run(path: Path, manifest: dict | None = None) -> str:
    """A short description of the run recorded in ``path/run.json`` (or in ``manifest``)."""
    m = manifest
    if m is None:
        try:
            m = json.loads((path / MANIFEST).read_text())
        except (OSError, ValueError):
            return "no run.json"
    if not isinstance(m, dict):
        return "no run.json"
    status = m.get("status", "?")
    if status == "running":
        status = "running when its process ended (killed or crashed; `wpl-mbd report` rebuilds its results)"
    command = " ".join(str(c) for c in m.get("command") or ["?"])
    return f"`{command}`, started {m.get('started_utc', '?')}, status {status}"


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
