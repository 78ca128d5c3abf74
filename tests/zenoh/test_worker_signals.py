"""A worker ends cleanly on SIGTERM even while it still waits for the router."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.zenoh


def _unused_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_sigterm_while_waiting_for_the_router_exits_zero():
    worker = subprocess.Popen(
        [
            sys.executable,
            "-P",
            "-m",
            "altraj.orchestrator.cli",
            "worker",
            "--study",
            "s",
            "--connect",
            f"tcp/127.0.0.1:{_unused_port()}",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(3.0)  # imported, and blocked waiting for a router that never comes
        assert worker.poll() is None
        worker.send_signal(signal.SIGTERM)
        assert worker.wait(timeout=10) == 0
        assert "Traceback" not in worker.stderr.read()
    finally:
        if worker.poll() is None:
            worker.kill()
            worker.wait()
