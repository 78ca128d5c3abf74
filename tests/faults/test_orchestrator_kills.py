"""The orchestrator SIGKILLed at random moments and resumed; workers started once stay up."""

from __future__ import annotations

import random
import time

import pytest
from fault_cluster import FaultCluster, assert_invariants

pytestmark = pytest.mark.zenoh


@pytest.mark.parametrize(("mode", "kills", "seed"), [("sync", 3, 11), ("async", 2, 12)])
def test_orchestrator_killed_and_resumed_recomputes_nothing(
    faults: FaultCluster, mode: str, kills: int, seed: int
) -> None:
    """Kill the orchestrator at a random delay after some progress (so in a fit,
    a dispatch or a snapshot write), restart it with --resume on the same store and
    port: the workers reconnect by themselves, every job is finished exactly once
    across the runs, and no job finished before a kill is evaluated after it."""
    rng = random.Random(seed)
    faults.configure(budget=28, mode=mode, initial_points=10)
    faults.start_study()
    workers = [faults.start_model_worker(f"w{i}", cost_s=0.1) for i in range(2)]
    restarts: list[tuple[float, set[str]]] = []  # (restart time, jobs finished before it)
    for _ in range(kills):
        faults.wait_finished(len(faults.finished_ids()) + 2)
        time.sleep(rng.uniform(0.0, 1.5))
        faults.orchestrator.kill()
        faults.orchestrator.wait()
        restarts.append((time.time(), set(faults.finished_ids())))
        faults.start_study(resume=True)
    summary = faults.finish()
    result = assert_invariants(faults.store, faults.evaluations, faults.watcher.poll())
    assert summary["stop_reason"] == "budget" and summary["exact_calls"] == 28
    assert result.rows == 28
    for restarted, done in restarts:
        again = [
            e["job_id"]
            for e in faults.evaluations_log()
            if e["event"] == "start" and e["time"] > restarted and e["job_id"] in done
        ]
        assert again == [], f"finished before a kill, evaluated after it: {again}"
    # the same processes all along: still running, or gone with status 0 after the
    # study's "finished" event (a worker leaves with its study unless --stay)
    assert all(w.poll() in (None, 0) for w in workers)
    ran_after_last = [e for e in faults.evaluations_log() if e["time"] > restarts[-1][0]]
    assert {e["pid"] for e in ran_after_last} <= {w.pid for w in workers}
