"""The Zenoh router restarted under running workers.

With the router embedded in the orchestrator, a router restart is an orchestrator
restart (test_orchestrator_kills.py). Here the router is a standalone process;
the orchestrator (``--connect`` to it) and the workers stay up across its restarts.
"""

from __future__ import annotations

import time

import pytest
from fault_cluster import FaultCluster, assert_invariants
from zenoh_cluster import free_endpoint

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
    # study's "finished" event (a worker leaves with its study unless --stay)
    assert all(w.poll() in (None, 0) for w in workers)
    assert len(faults.runs) == 1  # the orchestrator was never restarted
