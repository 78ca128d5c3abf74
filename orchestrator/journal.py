"""An append-only, fsync'd journal of job events: the durable record of a study.

One JSON object per line. ``submitted`` events record a job before it is sent to
a worker; ``finished`` events record its outcome and are on disk (written and
``fsync``'d) before :meth:`Journal.append` returns, which is what lets a worker's
result be acknowledged. A SIGKILL at any instruction leaves, at worst, a torn last
line, which :func:`read_journal` drops (that event was never acknowledged). A
damaged line anywhere else is not a kill's doing (a disk or an editor's): with
``strict=True`` (how a study is resumed) it stops the read with a
:class:`JournalError` naming the line, so an acknowledged result is never dropped
silently.

Dakota's restart file is the model: the journal alone lets a study resume
without re-running any finished evaluation.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from altraj.common.errors import UserError


class JournalError(UserError):
    """A journal line other than a torn last one is damaged (the message names it)."""


class Journal:
    """Append events to ``path`` durably; many events may share one fsync."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._drop_torn_tail()

    def _drop_torn_tail(self) -> None:
        """Cut a torn last line (a kill mid-write; never acknowledged), so that the next
        event starts on a line of its own instead of being glued to it and lost."""
        size = os.fstat(self._fd).st_size
        if size == 0:
            return
        with open(self.path, "rb") as fh:
            fh.seek(max(0, size - 65536))
            tail = fh.read()
        if tail.endswith(b"\n"):
            return
        cut = tail.rfind(b"\n")
        if cut < 0 and size > len(tail):  # a torn line longer than the window: end it
            os.write(self._fd, b"\n")
        else:
            os.truncate(self.path, size - len(tail) + cut + 1)
        os.fsync(self._fd)

    def append(self, *events: dict[str, Any]) -> None:
        """Write the events and fsync once (a group commit when several are given)."""
        if not events:
            return
        data = "".join(json.dumps(e, separators=(",", ":"), allow_nan=False) + "\n" for e in events)
        buffer = memoryview(data.encode())
        start = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            while buffer:  # os.write may write less (disk full, quota): finish or raise
                written = os.write(self._fd, buffer)
                if written <= 0:
                    raise OSError(f"{self.path}: journal write made no progress")
                buffer = buffer[written:]
            os.fsync(self._fd)
        except OSError:
            os.ftruncate(self._fd, start)  # no torn line for the next event to glue onto
            raise

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def read_journal(path: str | Path, *, strict: bool = False) -> list[dict[str, Any]]:
    """All complete events of a journal. A torn last line is skipped; any other damaged
    line is skipped too, unless ``strict``: then it raises :class:`JournalError` naming
    the line (the events' order is then the lines' order: event ``k`` is line ``k + 1``)."""
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    lines = data.splitlines()
    torn_last = not data.endswith(b"\n")
    events = []
    for number, line in enumerate(lines, start=1):
        try:
            event = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            event = None
        if isinstance(event, dict) and "event" in event:
            events.append(event)
        elif strict and not (torn_last and number == len(lines)):
            raise JournalError(
                f"{path} line {number} is damaged ({line[:60]!r}...): it may hold an "
                "acknowledged result; repair or delete that line, then resume again "
                "(nothing was changed)"
            )
    return events
