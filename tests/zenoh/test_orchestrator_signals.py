"""An orchestrator without workers stops on the first signal within a second, its store
intact (issue 13: stop means no new lease from that instant)."""

from __future__ import annotations

import signal
import socket
import subprocess
import time

import pytest

from altraj.common.processes import altraj_command
from altraj.orchestrator.store import load_study

pytestmark = pytest.mark.zenoh


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_signal_stops_an_orchestrator_without_workers_at_once(tmp_path):
    out = tmp_path / "s.h5"
    proc = subprocess.Popen(
        altraj_command(
            "orchestrator",
            "--study",
            "sig",
            "--out",
            str(out),
            "--quiet",
            "--listen",
            f"tcp/127.0.0.1:{_free_port()}",
        ),
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.2)  # the store appears once the initial DoE is journaled
        time.sleep(2.0)  # and the signal handlers are in place
        proc.send_signal(signal.SIGINT)
        stopped = time.monotonic()
        assert proc.wait(timeout=20) == 0
        assert time.monotonic() - stopped < 2.0  # nothing runs: nothing to wait for
        err = proc.stderr.read()
        assert "Traceback" not in err
        record = load_study(out)
        assert len(record.pending) == 20 and record.doe == []
        assert record.stop_reason == "stopped"  # --resume continues it
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
