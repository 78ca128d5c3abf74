"""Starting and stopping local child processes (workers, orchestrators) of altraj."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time


def python_command(*args: str) -> list[str]:
    """``python -P ...`` with this interpreter: -P keeps the working directory off
    sys.path, so a stray ``bench.py`` there cannot shadow our package."""
    return [sys.executable, "-P", *args]


def altraj_command(*args: str) -> list[str]:
    """``altraj ARGS`` run by this interpreter (no reliance on PATH)."""
    return python_command("-m", "altraj.orchestrator.cli", *args)


def proc_stat(pid: int) -> list[str]:
    """The fields of Linux's ``/proc/<pid>/stat`` after the command name (which may hold
    spaces and parentheses): [0] the state, [1] the parent pid, [11] / [12] user / system
    CPU time [clock ticks] (proc(5)). OSError if the process is gone."""
    with open(f"/proc/{pid}/stat") as stat:
        return stat.read().rsplit(")", 1)[1].split()


def spawn(commands: list[list[str]]) -> list[subprocess.Popen[bytes]]:
    """Start processes (stdin closed, stderr inherited, Zenoh logging at error level)."""
    env = dict(os.environ)
    env.setdefault("ZENOH_LOG", "error")
    return [subprocess.Popen(cmd, stdin=subprocess.DEVNULL, env=env) for cmd in commands]


def stop_processes(procs: list[subprocess.Popen[bytes]], grace_s: float) -> None:
    """SIGTERM every process still running (a worker then finishes its job), then
    SIGKILL whatever outlives ``grace_s`` seconds."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for proc in procs:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
