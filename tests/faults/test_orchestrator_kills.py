"""The orchestrator SIGKILLed at random moments and resumed; workers started once stay up."""

from __future__ import annotations

import random
import time

import pytest
from fault_cluster import FULL, FaultCluster, assert_invariants
from zenoh_cluster import wait_for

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
    # study's end on its finished key (a worker leaves with its study unless --stay)
    assert all(w.poll() in (None, 0) for w in workers)
    ran_after_last = [e for e in faults.evaluations_log() if e["time"] > restarts[-1][0]]
    assert {e["pid"] for e in ran_after_last} <= {w.pid for w in workers}


def test_orchestrator_killed_during_long_jobs_gets_their_results_without_rerun(
    faults: FaultCluster,
) -> None:
    """Kill the orchestrator (twice with ALTRAJ_FAULTS=full, else once) while both
    workers are in the middle of 2 s jobs and resume at once: the resumed orchestrator
    leaves those jobs to the live workers holding their (journaled) leases, takes
    their results, and evaluates nothing twice."""
    kills = 2 if FULL else 1
    faults.configure(budget=4 * kills, mode="sync", initial_points=4 * kills)
    faults.start_study()
    for i in range(2):
        faults.start_model_worker(f"w{i}", cost_s=2.0)
    for _ in range(kills):
        wait_for(lambda: faults.alive() and len(faults.busy_workers()) == 2, 60, "two busy")
        time.sleep(0.5)
        faults.orchestrator.kill()
        faults.orchestrator.wait()
        faults.start_study(resume=True)
    summary = faults.finish()
    result = assert_invariants(faults.store, faults.evaluations)
    assert summary["exact_calls"] == 4 * kills
    assert result.re_executions == 0, "an in-flight job was computed twice"
