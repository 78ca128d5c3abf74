"""The Zenoh router restarted under running workers.

With the router embedded in the orchestrator, a router restart is an orchestrator
restart (test_orchestrator_kills.py). Here the router is a standalone process;
the orchestrator (``--connect`` to it) and the workers stay up across its restarts.
"""

from __future__ import annotations

import time

import pytest
from fault_cluster import FULL, FaultCluster, assert_invariants
from zenoh_cluster import free_endpoint, wait_for

from altraj.orchestrator.store import load_study

pytestmark = pytest.mark.zenoh


def test_standalone_router_killed_twice_under_the_study(faults: FaultCluster) -> None:
    """SIGKILL the standalone router twice mid-study and restart it on its port: the
    orchestrator and the workers reconnect by themselves and the study completes."""
    endpoint = faults.endpoint
    router = faults.start_router(endpoint)
    faults.configure(budget=24, mode="sync", initial_points=8)
    faults.start_study(listen=free_endpoint(), connect=[endpoint])
    workers = [faults.start_model_worker(f"w{i}", cost_s=0.1) for i in range(2)]
    for _ in range(2):
        faults.wait_finished(len(faults.finished_ids()) + 3)
        router.kill()
        router.wait()
        time.sleep(0.5)
        router = faults.start_router(endpoint)
    summary = faults.finish()
    assert_invariants(faults.store, faults.evaluations)
    assert summary["exact_calls"] == 24
    # the same processes all along: still running, or gone with status 0 after the
    # study's end on its finished key (a worker leaves with its study unless --stay)
    assert all(w.poll() in (None, 0) for w in workers)
    assert len(faults.runs) == 1  # the orchestrator was never restarted


def test_router_flaps_during_running_jobs_fail_and_discard_nothing(faults: FaultCluster) -> None:
    """Standalone-router restarts (down ~1 s; 3 with ALTRAJ_FAULTS=full, else 1) while
    both workers are in the middle of 2 s jobs: no job is re-queued or failed, no
    finished result is refused: every evaluation runs once (a transport failure is not
    a worker failure)."""
    endpoint = faults.endpoint
    router = faults.start_router(endpoint)
    flaps = 3 if FULL else 1
    faults.configure(budget=2 * flaps + 2, mode="sync", initial_points=2 * flaps + 2)
    faults.start_study(listen=free_endpoint(), connect=[endpoint])
    for i in range(2):
        faults.start_model_worker(f"w{i}", cost_s=2.0)
    for _ in range(flaps):
        wait_for(lambda: len(faults.busy_workers()) == 2, 60, "both workers in a job")
        router.kill()
        router.wait()
        time.sleep(1.0)
        router = faults.start_router(endpoint)
        faults.wait_finished(len(faults.finished_ids()) + 1, timeout=60)
    summary = faults.finish()
    result = assert_invariants(faults.store, faults.evaluations)
    assert summary["exact_calls"] == 2 * flaps + 2 and summary["failed_calls"] == 0
    assert result.re_executions == 0, "an evaluation ran twice"
    assert all(row.attempt == 1 for row in load_study(faults.store).doe)
    log = faults.run_log()
    assert "rejected result" not in log and "re-queued" not in log, log
