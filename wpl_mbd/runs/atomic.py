"""Files replaced atomically: written beside the target, flushed to disk, then renamed over it.

A reader (or a crash) sees the old file or the new one, never a torn or empty one; a failed
write (full disk, no permission) leaves the old file and raises OutputError.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from ..errors import OutputError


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
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _MODE)
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    except BaseException:
        _remove(tmp)
        raise


def _remove(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except OSError:
        pass


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Replace ``path`` with ``text`` (UTF-8) atomically."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, data) -> Path:
    """Replace ``path`` with ``data`` as indented JSON, atomically (NaN/inf refused: they are not JSON)."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
