"""A worker frozen (SIGSTOP) past its lease: the job runs elsewhere, the late result is refused."""

from __future__ import annotations

import re
import signal
import time

import pytest
from fault_cluster import FaultCluster, assert_invariants
from zenoh_cluster import wait_for

from altraj.orchestrator.store import load_study

pytestmark = pytest.mark.zenoh


def test_frozen_worker_job_reruns_and_its_late_result_is_not_recorded(
    faults: FaultCluster,
) -> None:
    """--lease 2: freeze a worker in the middle of a job for 3.5 s (past the lease); another worker
    finishes that job; after SIGCONT the frozen worker completes its evaluation, its
    result is refused (rejected or duplicate, logged) and the job is recorded once."""
    # budget: enough work left after the freeze that the study still runs when the
    # frozen worker, thawed, reconnects and sends its late result
    faults.configure(budget=40, mode="sync", initial_points=8)
    faults.start_study(lease_s=2.0)
    frozen = faults.start_model_worker("frozen", cost_s=0.6)
    faults.start_model_worker("steady", cost_s=0.1)
    faults.wait_finished(1)  # both running, the study under way
    job_id = faults.wait_busy("frozen")["frozen"]
    frozen.send_signal(signal.SIGSTOP)
    frozen_at = time.monotonic()
    try:
        wait_for(lambda: job_id in faults.finished_ids(), 30, f"{job_id} finished elsewhere")
        time.sleep(max(0.0, frozen_at + 3.5 - time.monotonic()))  # well past the 2 s lease
    finally:
        frozen.send_signal(signal.SIGCONT)
    late = re.compile(rf"(rejected|duplicate) result job={re.escape(job_id)} worker=frozen")
    wait_for(lambda: late.search(faults.run_log()) is not None, 30, "the late result refused")
    summary = faults.finish()
    assert_invariants(faults.store, faults.evaluations)
    assert summary["exact_calls"] == 40
    assert faults.finished_ids().count(job_id) == 1
    rows = [r for r in load_study(faults.store).doe if r.job_id == job_id]
    assert [r.worker for r in rows] == ["steady"]
    ends = [e for e in faults.evaluations_log() if e["event"] == "end" and e["job_id"] == job_id]
    assert sorted(e["pid"] for e in ends) == sorted([frozen.pid, faults.workers["steady"].pid])
    # it survived and went back to work (running, or gone with exit status 0 once the
    # study's end (the finished key) reached it)
    assert frozen.poll() in (None, 0)
