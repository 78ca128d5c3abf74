"""Client commands that wait for a router (issue 13, items 9 and 13): they say what
they wait for, time out with one line, honour SIGINT/SIGTERM; a ``--drain`` worker
waits for its study to be served instead of exiting at once."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
from fault_cluster import FaultCluster
from zenoh_cluster import free_endpoint, wait_for

from altraj.common.processes import altraj_command

pytestmark = pytest.mark.zenoh


def test_monitor_once_with_no_router_exits_nonzero_within_15_s() -> None:
    """The acceptance case: nothing listens on the port; ``--once`` exits non-zero within
    15 s with one line saying no router answered."""
    start = time.monotonic()
    proc = subprocess.run(
        altraj_command("monitor", "--once", "--connect", free_endpoint(), "--study", "x"),
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert time.monotonic() - start < 15.0
    assert proc.returncode != 0
    assert "no router answered" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_monitor_and_worker_waiting_for_a_router_stop_on_a_signal(
    signum: int, tmp_path: Path
) -> None:
    """A monitor and a worker waiting for an absent router say so, and stop on the
    signal within two seconds without a traceback."""
    endpoint = free_endpoint()
    logs = [tmp_path / "monitor.err", tmp_path / "worker.err"]
    procs = []
    for args, log in zip(
        (("monitor", "--study", "x"), ("worker", "--study", "x")), logs, strict=True
    ):
        with log.open("wb") as err:
            procs.append(subprocess.Popen(altraj_command(*args, "--connect", endpoint), stderr=err))
    try:
        said = "waiting for the Zenoh router at"
        wait_for(lambda: all(said in log.read_text() for log in logs), 30, "both to say so")
        assert [p.poll() for p in procs] == [None, None]
        for proc in procs:
            proc.send_signal(signum)
        start = time.monotonic()
        for proc in procs:
            proc.wait(timeout=5)
        assert time.monotonic() - start < 2.0
        for log in logs:
            assert "Traceback" not in log.read_text(), log.read_text()
    finally:
        for proc in procs:
            proc.kill()


def test_a_drain_worker_waits_for_its_study_to_be_served(faults: FaultCluster) -> None:
    """A ``--drain`` worker started before the orchestrator (its router up, but not the
    study yet: a standalone router) waits; once the study is served it works and
    exits 0 when given no more jobs."""
    faults.start_router(faults.endpoint)
    cmd = faults.worker_command_for("drainer", cost_s=0.02)
    drainer = faults.start([*cmd, "--drain"], "drainer")
    # Under load the worker's start-up alone can take seconds: wait for its line,
    # then check that it keeps waiting rather than exiting (the bug: gone in 0.3 s).
    wait_for(lambda: "waiting for study" in faults.log("drainer"), 30.0, "the waiting line")
    time.sleep(2.0)
    assert drainer.poll() is None, faults.log("drainer")
    faults.configure(budget=8, initial_points=6)
    faults.start_study(listen=free_endpoint(), connect=[faults.endpoint])
    assert drainer.wait(timeout=60) == 0, faults.log("drainer")
    assert any(e["event"] == "end" for e in faults.evaluations_log())
