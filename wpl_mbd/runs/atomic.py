"""Files replaced atomically: written beside the target, flushed to disk, then renamed over it.

A reader (or a crash) sees the old file or the new one, never a torn or empty one; a failed
write (full disk, no permission) leaves the old file and raises OutputError. In a folder claimed
by this process (``runs.folder``) the file is listed in its run.json first; a full disk gives back
the folder's reserve, and ``write_text`` / ``write_json`` then try once more.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from ..errors import OutputError
from .folder import note_disk_full, note_written


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_MODE = 0o666 & ~_umask()  # what open() would give a new file (mkstemp gives 0600)


@contextmanager
def replacing(path: str | os.PathLike, suffix: str = ""):
    """Yield a temporary path beside ``path`` (ending in ``.tmp`` + ``suffix``); on success it is
    fsynced and renamed to ``path``."""
    path = Path(path)
    note_written(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + suffix)
    except OSError as exc:
        raise _failed(path, exc) from exc
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _MODE)
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise _failed(path, exc) from exc
    except BaseException:
        _remove(tmp)
        raise


def _failed(path: Path, exc: OSError) -> OutputError:
    """The one-line error of a failed write; ``room_given_back``: a full disk got the folder's reserve back."""
    error = OutputError(f"cannot write {path}: {exc.strerror or exc}")
    error.room_given_back = note_disk_full(path, exc)  # type: ignore[attr-defined]
    return error


def _remove(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except OSError:
        pass


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Replace ``path`` with ``text`` (UTF-8) atomically (once more after a full disk gave a reserve back)."""
    for attempt in (1, 2):
        try:
            with replacing(path) as tmp:
                tmp.write_text(text, encoding="utf-8")
            break
        except OutputError as exc:
            if attempt == 2 or not getattr(exc, "room_given_back", False):
                raise
    return Path(path)


def write_json(path: str | os.PathLike, data) -> Path:
    """Replace ``path`` with ``data`` as indented JSON, atomically (NaN/inf refused: they are not JSON)."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
