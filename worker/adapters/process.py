"""Run one external command in its own process group, with a wall-clock timeout that
kills the whole tree (the solver, its ``mpirun``, the ranks, any helper it forked).

The command gets a new session (``start_new_session=True``), so it leads a process
group of its own; on timeout, on cancellation, and also after a normal exit to reap
stray children, the group receives SIGTERM, then SIGKILL after a grace period. Standard output and
error go to files, never to pipes: a stray child holding a pipe open would
otherwise block the wait long after the solver itself has ended.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

_POLL_S = 0.05


@dataclass(frozen=True)
class Completed:
    """How a command ended: its exit status (negative = killed by that signal; None
    when it was killed for exceeding the timeout or on cancellation) and its
    wall-clock time [s]."""

    returncode: int | None
    timed_out: bool
    wall_s: float
    cancelled: bool = False


def group_alive(pgid: int) -> bool:
    """True while any non-zombie process is left in process group ``pgid``."""
    proc = Path("/proc")
    if not proc.is_dir():  # not Linux: signal 0 probes the group (zombies count as alive)
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return False
        return True
    for stat in proc.glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue  # the process ended while we looked
        state, pgrp = fields[0], int(fields[2])
        if pgrp == pgid and state not in ("Z", "X"):
            return True
    return False


def _signal_group(pgid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, sig)


def _wait_group(pgid: int, timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for the group to empty; True if it did."""
    deadline = time.monotonic() + timeout_s
    while group_alive(pgid):
        if time.monotonic() >= deadline:
            return False
        time.sleep(_POLL_S)
    return True


def kill_group(proc: subprocess.Popen[bytes], grace_s: float) -> None:
    """End every process of ``proc``'s group: SIGTERM, ``grace_s`` to exit, then SIGKILL.

    Reaps ``proc`` itself, so that the group leader does not linger as a zombie.
    """
    pgid = proc.pid  # the leader of a new session: its pid is the group id
    if group_alive(pgid):
        _signal_group(pgid, signal.SIGTERM)
        if not _wait_group(pgid, grace_s):
            _signal_group(pgid, signal.SIGKILL)
            _wait_group(pgid, grace_s)
    proc.wait()


def run_in_group(
    command: Sequence[str] | str,
    *,
    cwd: Path,
    env: Mapping[str, str],
    stdout_path: Path,
    stderr_path: Path,
    timeout_s: float | None,
    grace_s: float,
    shell: bool = False,
    cancel: threading.Event | None = None,
) -> Completed:
    """Run ``command`` to completion, until ``timeout_s`` or until ``cancel`` is set
    (checked every 50 ms), and leave no process behind.

    Raises ``OSError`` when the command cannot be started (missing executable, bad cwd).
    """
    start = time.monotonic()
    if cancel is not None and cancel.is_set():
        return Completed(returncode=None, timed_out=False, wall_s=0.0, cancelled=True)
    with stdout_path.open("wb") as out, stderr_path.open("wb") as err:
        proc = subprocess.Popen(
            command,
            cwd=cwd,
            env=dict(env),
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=err,
            shell=shell,
            start_new_session=True,
        )
    deadline = None if timeout_s is None else start + timeout_s
    timed_out = cancelled = False
    try:
        while proc.poll() is None:
            if cancel is not None and cancel.is_set():
                cancelled = True
                break
            if deadline is not None and time.monotonic() >= deadline:
                timed_out = True
                break
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=_POLL_S)
    finally:
        returncode = proc.poll()
        kill_group(proc, grace_s)
    return Completed(
        returncode=None if timed_out or cancelled else returncode,
        timed_out=timed_out,
        wall_s=time.monotonic() - start,
        cancelled=cancelled,
    )


def tail_lines(path: Path, n: int, max_bytes: int = 256 * 1024) -> list[str]:
    """The last ``n`` lines of a (possibly huge, possibly missing) text file."""
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - max_bytes))
            data = f.read()
    except OSError:
        return []
    return data.decode(errors="replace").splitlines()[-n:] if n > 0 else []
