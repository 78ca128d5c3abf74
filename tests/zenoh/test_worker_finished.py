"""A worker leaves on the study's end, announced on ``altraj/<study>/finished`` (real
worker process, a router and dispatcher in the test process, 127.0.0.1 only)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import zenoh
from zenoh_cluster import Cluster, free_endpoint, wait_for

from altraj.common.keys import StudyKeys
from altraj.common.messages import Finished
from altraj.common.session import open_session, router_transport
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.evaluator import EvaluationResult

pytestmark = pytest.mark.zenoh
KEYS = StudyKeys("s1")
STILL_S = 1.0  # a worker that should stay is checked this long after the put


@pytest.fixture
def served(cluster: Cluster) -> Iterator[tuple[zenoh.Session, Dispatcher, list[EvaluationResult]]]:
    """A router on the cluster's endpoint serving study s1 with two jobs."""
    cluster.endpoint = free_endpoint()
    session = open_session(router_transport((cluster.endpoint,)))
    recorded: list[EvaluationResult] = []
    dispatcher = Dispatcher(session, "s1", record=recorded.extend, config=DispatcherConfig())
    for i in range(2):
        dispatcher.submit(f"j{i}", [i + 1.0, 0, 0, 0, 0, 0])
    dispatcher.start()
    try:
        yield session, dispatcher, recorded
    finally:
        dispatcher.close()
        session.close()


def test_worker_ignores_garbage_and_a_stop_then_leaves_on_the_end(
    cluster: Cluster, served: tuple[zenoh.Session, Dispatcher, list[EvaluationResult]]
) -> None:
    session, dispatcher, recorded = served
    worker = cluster.start_worker("w-end")
    wait_for(lambda: len(recorded) == 2, 60, "both jobs recorded")
    session.put(KEYS.finished, b'{"kind": "finished", "study": "s1"}')  # no reason: invalid
    session.put(KEYS.finished, b"\xff not json")
    session.put(KEYS.finished, Finished(study="s1", reason="stopped").encode())  # resumable
    time.sleep(STILL_S)
    assert worker.poll() is None, cluster.log("w-end")
    assert "unreadable finished message" in cluster.log("w-end")
    dispatcher.announce_finished("budget")
    assert worker.wait(20) == 0, cluster.log("w-end")
    assert "finished (budget) after 2 jobs here" in cluster.log("w-end").splitlines()[-1]


def test_worker_does_not_leave_on_progress_events(
    cluster: Cluster, served: tuple[zenoh.Session, Dispatcher, list[EvaluationResult]]
) -> None:
    """The old announcement, a ``finished`` progress event, is for monitors only: the
    worker no longer subscribes to progress (three events a job would reach it)."""
    session, dispatcher, recorded = served
    worker = cluster.start_worker("w-progress")
    wait_for(lambda: len(recorded) == 2, 60, "both jobs recorded")
    dispatcher.publish_progress({"event": "finished", "reason": "budget"})
    time.sleep(STILL_S)
    assert worker.poll() is None, cluster.log("w-progress")
    probe = session.declare_publisher(KEYS.progress)
    try:
        assert not probe.matching_status.matching, "a worker subscribes to progress"
    finally:
        probe.undeclare()
