"""An orchestrator without workers stops on a second signal, its store intact."""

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


def test_second_signal_stops_an_orchestrator_waiting_on_jobs(tmp_path):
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
        time.sleep(1.0)
        assert proc.poll() is None  # the first signal waits for the jobs in flight
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 2
        err = proc.stderr.read()
        assert "stopped again" in err and "Traceback" not in err
        record = load_study(out)
        assert len(record.pending) == 20 and record.doe == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
