"""The private extraction cache of FMU files: one verified folder per FMU file, for one user.

**Where.** ``$WPL_MBD_FMU_CACHE`` when set, else ``$XDG_CACHE_HOME/wpl-mbd/fmu`` (an absolute
``XDG_CACHE_HOME``; a relative one is ignored, as the XDG specification says), else
``~/.cache/wpl-mbd/fmu``. The root is created with mode 0700 and checked before every use,
wherever it comes from: a folder, not a symbolic link, owned by the user, no permission bit for
group or others (``0o077``), inside folders only the user or root can change (a folder writable
by group or others needs its sticky bit, as ``/tmp`` has). A root that fails is refused
(:class:`CacheError`, one line); nothing in it is read, changed or removed.

**Entries.** ``<root>/<SHA-256 of the FMU file>/`` holds ``manifest.json`` and ``fmu/``: the
archive's files and, for an FMU that ships sources only, the binary compiled for this machine.
The manifest, written at extraction, lists the SHA-256 of every file. On every load an entry is
trusted only when the entry is a folder (not a link) owned by the user with mode 0700; everything
in it is a folder or a regular file (no link, device or pipe), owned by the user, not writable by
group or others; the manifest names this FMU file, lists exactly the members of the archive
being loaded with the SHA-256 of their content there, and as built files exactly the ones the
caller compiles (:class:`Build`); ``fmu/`` holds exactly those files, each with its hash. An entry
that fails is logged (one line naming what is wrong), removed and extracted again.

**Writing.** Under an exclusive lock (``<root>/.lock``, flock): the archive is extracted into a
temporary folder inside the root (``.tmp-*``, 0700), the caller's build step compiles into it,
the manifest is written, the folder is verified as above and renamed to the entry's name. Other
processes see no entry or a complete one, and the compile step never writes into a verified
entry. Leftovers of a killed process (``.tmp-*``, ``.trash-*``) are removed by the next process
that takes the lock. Where flock is not available (some network file systems) the same steps
run unlocked: a rename that loses the race drops its own folder and checks the winner's.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io
import json
import logging
import os
import secrets
import shutil
import stat
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from wpl_mbd.errors import WplError

_log = logging.getLogger("wpl_mbd.fmu_cache")

MANIFEST = "manifest.json"
CONTENT = "fmu"  # the extracted FMU inside an entry
LOCK = ".lock"
FORMAT = 1  # of manifest.json
_TMP, _TRASH = ".tmp-", ".trash-"
_ATTEMPTS = 3
_MISSING = "does not exist"
_ALLOWED_ROOT = "allowed: a folder of your own with mode 0700 (or set WPL_MBD_FMU_CACHE to another folder)"


class CacheError(WplError, OSError):
    """The cache cannot be used safely, or an FMU cannot be extracted into it (one line, naming the folder or file)."""


def cache_root() -> Path:
    """The cache's root folder (not created or checked here: :func:`open_root` does both)."""
    override = os.environ.get("WPL_MBD_FMU_CACHE")
    if override:
        return Path(override)
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):
        return Path(xdg) / "wpl-mbd" / "fmu"
    try:
        home = Path.home()
    except RuntimeError as e:
        home, why = Path(), str(e)
    else:
        why = f"HOME = {str(home)!r} is not an absolute path"
    if not home.is_absolute():
        raise CacheError(f"FMU cache: no home folder to put it in ({why}); set WPL_MBD_FMU_CACHE or XDG_CACHE_HOME")
    return home / ".cache" / "wpl-mbd" / "fmu"


def _mode(st: os.stat_result) -> str:
    return f"{stat.S_IMODE(st.st_mode):#o}"


def _ancestor_problem(folder: Path) -> str | None:
    euid = os.geteuid()
    for p in (folder, *folder.parents):
        st = os.stat(p)
        if st.st_uid not in (0, euid):
            return f"its folder {p} is owned by uid {st.st_uid}, who could replace the cache"
        if st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX:
            return (
                f"its folder {p} is writable by group or others (mode {_mode(st)}, no sticky bit), "
                "so they could replace the cache"
            )
    return None


def _mkdir_private(folder: Path) -> None:
    """Create ``folder`` with mode 0700 whatever the umask (what XDG says for a missing cache folder) unless it exists."""
    if os.path.lexists(folder):
        return
    try:
        os.mkdir(folder, 0o700)
    except FileExistsError:  # made by another process meanwhile
        return
    os.chmod(folder, 0o700)


def open_root(root: Path | None = None) -> Path:
    """The cache root (default :func:`cache_root`), created 0700 when missing, checked; CacheError if unsafe."""
    given = Path(os.path.abspath(root if root is not None else cache_root()))
    try:
        for folder in reversed(given.parents):
            _mkdir_private(folder)
        parent = Path(os.path.realpath(given.parent))  # the folders as they are: a link in the path is followed once
        problem = _ancestor_problem(parent)
        root = parent / given.name
        if problem is None:
            _mkdir_private(root)
            st = os.lstat(root)
    except OSError as e:
        raise CacheError(f"FMU cache {given}: cannot create or read it: {e.strerror or e}; {_ALLOWED_ROOT}") from None
    if problem is not None:
        raise CacheError(
            f"FMU cache {given}: {problem}; allowed: folders only you or root can change "
            "(or set WPL_MBD_FMU_CACHE to a folder of yours)"
        )
    if stat.S_ISLNK(st.st_mode):
        problem = f"is a symbolic link (to {os.readlink(root)})"
    elif not stat.S_ISDIR(st.st_mode):
        problem = "is not a folder"
    elif st.st_uid != os.geteuid():
        problem = f"is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})"
    elif st.st_mode & 0o077:
        problem = f"has mode {_mode(st)}, open to group or others"
    else:
        return root
    raise CacheError(f"FMU cache {given}: {problem}; {_ALLOWED_ROOT}")


def root_of(folder: Path) -> Path:
    """The cache root of an FMU folder returned by :func:`extracted`."""
    return folder.parent.parent


@dataclass(frozen=True, eq=False)
class Archive:
    """An FMU file read into memory: its SHA-256 and the SHA-256 of each member's content, by path."""

    name: str  # the file, for messages
    data: bytes
    digest: str  # SHA-256 of the whole file, 64 hex digits
    files: Mapping[str, str]  # member path (normalised, "/"-separated) -> SHA-256
    folders: frozenset[str]  # folder members (and the folders of the files)
    _members: Mapping[str, zipfile.ZipInfo] = field(repr=False, compare=False)

    @classmethod
    def read(cls, path: Path) -> Archive:
        """Read ``path``; CacheError when it cannot be read or a member could not be extracted where it says."""
        try:
            data = path.read_bytes()
            return cls._parse(path, data)
        except (OSError, zipfile.BadZipFile) as e:
            if isinstance(e, CacheError):
                raise
            raise CacheError(f"FMU {path}: cannot be read as a zip archive: {e}") from None

    @classmethod
    def _parse(cls, path: Path, data: bytes) -> Archive:
        files: dict[str, str] = {}
        members: dict[str, zipfile.ZipInfo] = {}
        folders: set[str] = set()
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            for info in zf.infolist():
                raw = info.filename.replace("\\", "/")
                p = PurePosixPath(raw)
                if p.is_absolute() or not p.parts or ".." in p.parts:
                    raise CacheError(
                        f"FMU {path}: member {info.filename!r} points outside the FMU's folder; "
                        "allowed: relative paths without '..'"
                    )
                rel = str(p)
                folders.update(str(q) for q in p.parents if str(q) != ".")
                if raw.endswith("/"):
                    folders.add(rel)
                    continue
                if rel in members:
                    raise CacheError(f"FMU {path}: holds two members named {rel!r}; allowed: one per path")
                members[rel] = info
                files[rel] = hashlib.sha256(zf.read(info)).hexdigest()
        clash = sorted(folders & files.keys())
        if clash:
            raise CacheError(f"FMU {path}: member {clash[0]!r} is both a file and a folder; allowed: one of them")
        return cls(str(path), data, hashlib.sha256(data).hexdigest(), files, frozenset(folders), members)


@dataclass(frozen=True)
class Build:
    """What an FMU needs beyond its archive (the binary of a source-only FMU): ``files``, their paths
    in the FMU's folder; ``make(folder)`` writes them into a fresh extraction, before it is verified."""

    files: tuple[str, ...]
    make: Callable[[Path], None]

    def __post_init__(self) -> None:
        for f in self.files:
            p = PurePosixPath(f)
            if p.is_absolute() or ".." in p.parts or str(p) != f:
                raise CacheError(f"the file to build {f!r} is not a plain path inside the FMU's folder (no '..')")


def _sha256(path: Path) -> str:
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    with open(fd, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _private_problem(what: str, st: os.stat_result, bits: int) -> str | None:
    """What makes one item of an entry untrustworthy: a link, a special file, another owner, ``bits`` of its mode set."""
    if stat.S_ISLNK(st.st_mode):
        return f"{what} is a symbolic link"
    if not (stat.S_ISDIR(st.st_mode) or stat.S_ISREG(st.st_mode)):
        return f"{what} is neither a regular file nor a folder"
    if st.st_uid != os.geteuid():
        return f"{what} is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})"
    if st.st_mode & bits:
        allowed = "open to group or others; allowed: 0700" if bits == 0o077 else "writable by group or others"
        return f"{what} has mode {_mode(st)}, {allowed}"
    return None


def _walk(top: Path) -> Iterator[tuple[str, os.stat_result]]:
    """(path relative to ``top``, lstat) of everything below ``top``; links are not followed."""
    stack = [""]
    while stack:
        rel = stack.pop()
        with os.scandir(top / rel) as it:
            items = sorted(it, key=lambda e: e.name)
        for item in items:
            path = f"{rel}/{item.name}" if rel else item.name
            st = item.stat(follow_symlinks=False)
            yield path, st
            if stat.S_ISDIR(st.st_mode):
                stack.append(path)


def _manifest_problem(entry: Path, archive: Archive, built: tuple[str, ...]) -> tuple[str | None, dict[str, str]]:
    try:
        fd = os.open(entry / MANIFEST, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        with open(fd, encoding="utf-8") as fh:
            manifest = json.load(fh)
    except ValueError as e:
        return f"{MANIFEST} is not JSON ({e})", {}
    if not (
        isinstance(manifest, dict)
        and manifest.get("format") == FORMAT
        and isinstance(manifest.get("files"), dict)
        and isinstance(manifest.get("built"), dict)
        and all(isinstance(v, str) for v in manifest["built"].values())
    ):
        return f"{MANIFEST} is not a manifest of format {FORMAT}", {}
    if manifest.get("fmu_sha256") != archive.digest:
        return f"{MANIFEST} is for the FMU file with SHA-256 {manifest.get('fmu_sha256')!r}", {}
    if manifest["files"] != dict(archive.files):
        return f"{MANIFEST} does not list the FMU's members with the SHA-256 of their content", {}
    if sorted(manifest["built"]) != sorted(built):
        return f"{MANIFEST} lists the built files {sorted(manifest['built'])}; allowed: {sorted(built)}", {}
    return None, manifest["built"]


def _entry_problem(entry: Path, archive: Archive, built: tuple[str, ...]) -> str | None:
    """What makes ``entry`` untrustworthy as the extraction of ``archive`` (None: nothing)."""
    try:
        st = os.lstat(entry)
    except FileNotFoundError:
        return _MISSING
    except OSError as e:
        return f"the folder cannot be read ({e.strerror or e})"
    problem = _private_problem("the folder", st, 0o077)
    if problem is not None:
        return problem
    try:
        return _content_problem(entry, archive, built)
    except OSError as e:  # e.g. removed by another process while it was read: checked again under the lock
        return f"it cannot be read ({e})"


def _content_problem(entry: Path, archive: Archive, built: tuple[str, ...]) -> str | None:
    names = sorted(os.listdir(entry))
    if names != sorted((CONTENT, MANIFEST)):
        return f"it holds {names}; allowed: {sorted((CONTENT, MANIFEST))}"
    for name in names:
        problem = _private_problem(name, os.lstat(entry / name), 0o022)
        if problem is not None:
            return problem
    problem, hashes = _manifest_problem(entry, archive, built)
    if problem is not None:
        return problem
    expected = {**archive.files, **hashes}
    folders = set(archive.folders) | {str(q) for f in expected for q in PurePosixPath(f).parents if str(q) != "."}
    seen: set[str] = set()
    for rel, st in _walk(entry / CONTENT):
        problem = _private_problem(f"{CONTENT}/{rel}", st, 0o022)
        if problem is not None:
            return problem
        if stat.S_ISDIR(st.st_mode):
            if rel not in folders:
                return f"it holds the folder {CONTENT}/{rel}, which is not in the FMU"
            continue
        if rel not in expected:
            return f"it holds {CONTENT}/{rel}, which is neither in the FMU nor built from it"
        digest = _sha256(entry / CONTENT / rel)
        if digest != expected[rel]:
            whose = "the compiled one's" if rel in hashes else "the FMU's"
            return f"{CONTENT}/{rel} has SHA-256 {digest}, {whose} is {expected[rel]}"
        seen.add(rel)
    missing = sorted(expected.keys() - seen)
    if missing:
        return f"it lacks {CONTENT}/{missing[0]}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
    return None


def _remove(path: Path) -> None:
    """Remove a file, a link (not what it points to) or a folder tree; what cannot be removed stays."""
    try:
        if stat.S_ISDIR(os.lstat(path).st_mode):
            shutil.rmtree(path, ignore_errors=True)  # fd-based on Linux: does not follow links
        else:
            os.unlink(path)
    except OSError:
        pass


def _discard(root: Path, entry: Path) -> None:
    """Move ``entry`` out of the way (one rename: no one sees it half removed), then remove it."""
    trash = root / f"{_TRASH}{entry.name[:16]}-{secrets.token_hex(4)}"
    try:
        os.rename(entry, trash)
    except FileNotFoundError:
        return
    _remove(trash)


@contextlib.contextmanager
def _locked(root: Path) -> Iterator[bool]:
    """Hold the cache's lock (True), or go on without it (False) where flock is not supported."""
    try:
        fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    except OSError as e:
        raise CacheError(f"FMU cache {root}: cannot open its lock file {LOCK}: {e.strerror or e}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            locked = True
        except OSError as e:
            _log.debug("FMU cache %s: no flock (%s); extracting without the lock", root, e)
            locked = False
        yield locked
    finally:
        os.close(fd)  # releases the lock


def _extract(root: Path, archive: Archive, build: Build | None) -> Path:
    """A verified extraction of ``archive`` (and ``build``) in a new temporary folder inside ``root``."""
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f"{_TMP}{archive.digest[:16]}-"))
    _log.debug("FMU cache: extracting %s into %s", archive.name, tmp)
    try:
        content = tmp / CONTENT
        content.mkdir(0o755)
        for rel in sorted(archive.folders):
            (content / rel).mkdir(0o755, parents=True, exist_ok=True)
        with zipfile.ZipFile(io.BytesIO(archive.data)) as zf:
            for rel, info in archive._members.items():
                target = content / rel
                target.parent.mkdir(0o755, parents=True, exist_ok=True)
                fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
                with zf.open(info) as src, open(fd, "wb") as dst:
                    shutil.copyfileobj(src, dst)
        built: dict[str, str] = {}
        if build is not None:
            build.make(content)
            for rel in build.files:
                try:
                    built[rel] = _sha256(content / rel)
                except OSError as e:
                    raise CacheError(
                        f"FMU {archive.name}: its build step did not write {rel}: {e.strerror or e}"
                    ) from None
        for rel, st in _walk(content):  # what the build step (a compiler, under any umask) made: not group-writable
            if st.st_mode & 0o022 and not stat.S_ISLNK(st.st_mode):
                os.chmod(content / rel, stat.S_IMODE(st.st_mode) & ~0o022)
        manifest = {"format": FORMAT, "fmu_sha256": archive.digest, "files": dict(archive.files), "built": built}
        fd = os.open(tmp / MANIFEST, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        with open(fd, "w", encoding="utf-8") as fh:
            json.dump(manifest, fh, indent=1, sort_keys=True)
        problem = _entry_problem(tmp, archive, build.files if build is not None else ())
        if problem is not None:
            raise CacheError(f"FMU {archive.name}: its extraction into {tmp} fails the cache's checks: {problem}")
        return tmp
    except BaseException:
        _remove(tmp)
        raise


def extracted(archive: Archive, build: Build | None = None, root: Path | None = None) -> Path:
    """The verified folder of ``archive`` in the cache: the entry's ``fmu/``, extracted (and built) now
    when there is none or the one there fails the checks. CacheError when the cache cannot be used."""
    root = open_root(root)
    entry = root / archive.digest
    built = build.files if build is not None else ()
    if _entry_problem(entry, archive, built) is None:
        return entry / CONTENT
    with _locked(root) as locked:
        if locked:  # every extraction runs under the lock: what is left is a killed process's
            for name in os.listdir(root):
                if name.startswith((_TMP, _TRASH)):
                    _remove(root / name)
        problem = _MISSING
        for _ in range(_ATTEMPTS):
            problem = _entry_problem(entry, archive, built) or ""
            if not problem:
                return entry / CONTENT
            if problem != _MISSING:
                _log.warning("FMU cache: entry %s: %s; removed, extracting %s again", entry, problem, archive.name)
                _discard(root, entry)
            tmp = _extract(root, archive, build)
            try:
                os.rename(tmp, entry)
            except OSError as e:
                _remove(tmp)
                if e.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise CacheError(f"FMU cache {root}: cannot move an extraction to {entry}: {e.strerror}") from None
                continue  # another process (without the lock) put its entry there first: check that one
            _log.info("FMU cache: extracted %s into %s", archive.name, entry)
            return entry / CONTENT
    raise CacheError(
        f"FMU cache {root}: the entry {entry} of {archive.name} still fails its checks "
        f"after {_ATTEMPTS} extractions: {problem}"
    )
