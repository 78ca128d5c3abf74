"""Group commit on the dispatcher's result path, with real worker processes.

The test orchestrator (harness_orchestrator.py) journals each ``record`` call as one
append (one fsync) and can be made slow to record, or SIGKILLed right after an
append and before the acks of its results.
"""

from __future__ import annotations

import signal
from collections import Counter

import pytest
from zenoh_cluster import Cluster, wait_for

from altraj.orchestrator.journal import read_journal

pytestmark = pytest.mark.zenoh

JOBS = 12
WORKERS = 4


def _start(cluster: Cluster, *args: str) -> None:
    cluster.start_orchestrator(
        "--jobs", str(JOBS), "--journal", str(cluster.tmp / "results.journal"), *args
    )


def test_results_that_arrive_together_share_one_fsync(cluster: Cluster) -> None:
    """While one record call is on the (slow) disk, the results of the other workers
    wait and are then journaled by one call: fewer record calls (fsyncs) than results,
    each result journaled once."""
    _start(cluster, "--record-delay", "0.3")
    workers = [cluster.start_worker(f"w{i}", "--drain", "--cost", "0.05") for i in range(WORKERS)]
    summary = cluster.summary(timeout=60)["s1"]
    batches = summary["record_batches"]
    assert sum(batches) == JOBS and summary["recorded_counts"] == {f"j{i}": 1 for i in range(JOBS)}
    assert max(batches) >= 2 and len(batches) < JOBS, batches
    lines = read_journal(cluster.tmp / "results.journal")
    assert Counter(e["job_id"] for e in lines) == {f"j{i}": 1 for i in range(JOBS)}
    assert Counter(e["batch"] for e in lines) == dict(enumerate(batches, start=1))
    assert [w.wait(10) for w in workers] == [0] * WORKERS


def test_crash_between_journal_and_ack_loses_nothing(cluster: Cluster) -> None:
    """SIGKILL right after the second group commit, before its acks: a restarted
    orchestrator (the journaled jobs left out) gets every other job done, the workers
    (never stopped) re-send the unacknowledged results, which are not recorded again,
    and every job is journaled exactly once across the two runs."""
    journal = cluster.tmp / "results.journal"
    _start(cluster, "--record-delay", "0.3", "--kill-after-records", "2")
    workers = [cluster.start_worker(f"w{i}", "--cost", "0.05") for i in range(WORKERS)]
    first = cluster.orchestrator
    assert first is not None
    assert first.wait(60) == -signal.SIGKILL
    killed_batch = [e["job_id"] for e in read_journal(journal) if e["batch"] == 2]
    assert killed_batch, "the killed commit journaled nothing"
    _start(cluster, "--skip-journaled", "--linger", "1")
    summary = cluster.summary(timeout=60)["s1"]
    lines = read_journal(journal)
    assert Counter(e["job_id"] for e in lines) == {f"j{i}": 1 for i in range(JOBS)}
    assert not set(killed_batch) & set(summary["recorded_counts"])
    wait_for(lambda: all(w.poll() is None for w in workers), 5, "workers still up")


def test_a_failed_group_commit_acknowledges_none_and_the_workers_resend(cluster: Cluster) -> None:
    """The first two record calls fail (a full disk): none of their results is
    acknowledged, the workers re-send them, and every job is journaled exactly once."""
    _start(cluster, "--record-delay", "0.1", "--fail-records", "2")
    workers = [cluster.start_worker(f"w{i}", "--drain", "--cost", "0.05") for i in range(WORKERS)]
    summary = cluster.summary(timeout=60)["s1"]
    assert summary["failed_records"] == 2
    assert summary["recorded_counts"] == {f"j{i}": 1 for i in range(JOBS)}
    lines = read_journal(cluster.tmp / "results.journal")
    assert Counter(e["job_id"] for e in lines) == {f"j{i}": 1 for i in range(JOBS)}
    assert not summary["pending"]
    assert [w.wait(10) for w in workers] == [0] * WORKERS
