"""Stop means stop (issue 13, item 1): from the instant of a SIGTERM or a ``stop``
command no job is leased; the jobs running finish (or, with nothing running, the
orchestrator exits within a second); the queued ones stay pending for ``--resume``.
"""

from __future__ import annotations

import signal
import time

import pytest
from fault_cluster import FaultCluster, assert_invariants
from zenoh_cluster import wait_for

from altraj.common.keys import StudyKeys
from altraj.common.messages import Control, ControlReply, decode
from altraj.orchestrator.store import load_study

pytestmark = pytest.mark.zenoh
RACE_S = 0.3  # a pull answered just before the signal starts within this


def _starts_after(faults: FaultCluster, t: float) -> list[str]:
    return [
        e["job_id"] for e in faults.evaluations_log() if e["event"] == "start" and e["time"] > t
    ]


def test_sigterm_during_the_doe_leases_nothing_more(faults: FaultCluster) -> None:
    """Two workers at 0.8 s per job, SIGTERM once both run: no evaluation starts after
    the signal; the orchestrator exits 0 once the two running jobs reported; the rest
    of the DoE is pending in the store and ``--resume`` completes the study."""
    faults.configure(budget=10, initial_points=10)
    faults.start_study()
    for i in range(2):
        faults.start_model_worker(f"w{i}", cost_s=0.8)
    wait_for(lambda: len(faults.busy_workers()) == 2, 30, "both workers at work")
    stopped_at = time.time()
    faults.orchestrator.send_signal(signal.SIGTERM)
    summary = faults.finish(timeout=10)
    assert time.time() - stopped_at < 4.0
    assert summary["stop_reason"] == "stopped"
    assert _starts_after(faults, stopped_at + RACE_S) == []
    record = load_study(faults.store)
    assert len(record.doe) <= 4 and len(record.pending) >= 6
    faults.start_study(resume=True)
    assert faults.finish()["exact_calls"] == 10
    assert_invariants(faults.store, faults.evaluations)


def test_pause_then_stop_and_stop_without_workers_exit_within_a_second(
    faults: FaultCluster,
) -> None:
    """``pause`` (the running job finishes, nothing new starts) then ``stop``: the
    orchestrator exits within a second. Then, resumed with no worker at all, a
    ``stop`` ends it within a second too."""
    faults.configure(budget=12, initial_points=10)
    faults.start_study()
    session, keys = faults.open_client(), StudyKeys(faults.study)
    faults.start_model_worker("w0", cost_s=0.5)
    faults.wait_finished(1)

    def control(command: str) -> ControlReply:
        reply = faults.ask(session, keys.control, Control(command=command).encode())
        return decode(ControlReply, reply)

    assert control("pause").paused
    paused_at = time.time()
    time.sleep(1.0)  # the running job reports
    assert _starts_after(faults, paused_at + RACE_S) == []
    start = time.monotonic()
    control("stop")
    assert faults.finish(timeout=10)["stop_reason"] == "stopped"
    assert time.monotonic() - start < 1.5
    faults.workers["w0"].kill()
    faults.start_study(resume=True)
    faults.ask(session, keys.status, b"")
    start = time.monotonic()
    control("stop")
    assert faults.finish(timeout=10)["stop_reason"] == "stopped"
    assert time.monotonic() - start < 1.5
