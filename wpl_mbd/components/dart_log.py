"""DART's own warnings, counted and summarised instead of streamed to stderr (issue 11, item 4).

DART's C++ logger (``dtwarn`` / ``DART_WARN``) writes to the process's file descriptor 2
and dartpy offers no switch for it (``dartpy.common`` only has ``warn`` to *write* one). So
:class:`DartWarnings` points fd 2 at a temporary file while DART calls run
(``with warnings.capture(): ...``), then reads what was written: a line of the form
``Warning [File.hpp:123] message`` is counted by its message (the joint or body names kept,
the source location dropped); any other text is passed on to the real stderr unchanged.

The redirection costs two ``dup2`` and one ``lseek`` system call per ``capture`` (a few
microseconds); the file is read only when something was written.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections import Counter
from typing import IO

#: ``Warning [GenericJoint.hpp:2291] [GenericJoint::...] text`` with ANSI colour codes around.
_WARNING = re.compile(r"^(?:\x1b\[[0-9;]*m)*Warning \[[^\]]*\](?:\x1b\[[0-9;]*m)*\s*(.*)$")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class DartWarnings:
    """Counts of DART's warnings by message; ``total`` and :meth:`summary` for the report.

    ``with warnings.capture(): ...`` runs the body with fd 2 pointed at a temporary file. The
    real fd 2 is duplicated once, at the first capture, and put back after every capture: a
    component's captures all restore the stderr it had when it first stepped.
    """

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.latest: list[str] = []  # the messages of the latest capture, in order
        self._file: IO[bytes] | None = None
        self._fd = self._saved = -1

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def capture(self) -> DartWarnings:
        return self

    def __enter__(self) -> DartWarnings:
        if self._saved < 0:
            self._file = tempfile.TemporaryFile()
            self._fd, self._saved = self._file.fileno(), os.dup(2)
        if self.latest:
            self.latest = []
        os.dup2(self._fd, 2)
        return self

    def __exit__(self, *exc) -> None:
        os.dup2(self._saved, 2)
        if os.lseek(self._fd, 0, os.SEEK_CUR):  # something was written
            self._collect()

    def _collect(self) -> None:
        os.lseek(self._fd, 0, os.SEEK_SET)
        chunks = []
        while chunk := os.read(self._fd, 1 << 16):
            chunks.append(chunk)
        text = b"".join(chunks).decode("utf-8", "replace")
        os.lseek(self._fd, 0, os.SEEK_SET)
        os.ftruncate(self._fd, 0)
        passed = []
        for line in text.splitlines(keepends=True):
            match = _WARNING.match(line.rstrip("\n"))
            if match:
                message = _ANSI.sub("", match.group(1)).strip()
                self.counts[message] += 1
                self.latest.append(message)
            else:
                passed.append(line)
        if passed:  # not DART's: hand it on to the real stderr
            os.write(2, "".join(passed).encode())

    def summary(self, limit: int = 3) -> str:
        """One line: the total and the most frequent messages with their counts ('' if none)."""
        if not self.counts:
            return ""
        top = "; ".join(f"{n} x {message}" for message, n in self.counts.most_common(limit))
        more = len(self.counts) - limit
        rest = f"; and {more} other kind{'s' if more > 1 else ''}" if more > 0 else ""
        plural = "s" if self.total > 1 else ""
        return f"DART printed {self.total} warning{plural} ({len(self.counts)} kinds): {top}{rest}"

    def close(self) -> None:
        """Release the file and the duplicate of fd 2 (the counts stay)."""
        if self._saved >= 0:
            assert self._file is not None  # opened with the duplicate of fd 2
            os.close(self._saved)
            self._file.close()
            self._file, self._fd, self._saved = None, -1, -1
