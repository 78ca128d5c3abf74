"""What workers and monitors hear: a worker leaves on the study's end, announced on
``altraj/<study>/finished``; a progress subscriber gets every job's state changes,
numbered (real worker process, a router and dispatcher in the test process,
127.0.0.1 only)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import zenoh
from zenoh_cluster import Cluster, free_endpoint, wait_for

from altraj.common.keys import StudyKeys
from altraj.common.messages import Finished, Progress, decode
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


def test_progress_subscriber_gets_each_state_change_numbered(
    cluster: Cluster, served: tuple[zenoh.Session, Dispatcher, list[EvaluationResult]]
) -> None:
    """Events are built only while someone listens, but every one takes a number: a
    monitor that subscribes late sees the count of those it missed in ``seq``."""
    _, dispatcher, recorded = served
    worker = cluster.start_worker("w-seen")
    wait_for(lambda: len(recorded) == 2, 60, "both jobs recorded unheard")
    monitor = cluster.open_client()
    events: list[Progress] = []
    subscriber = monitor.declare_subscriber(
        KEYS.progress, lambda s: events.append(decode(Progress, s.payload.to_bytes()))
    )
    try:
        wait_for(lambda: dispatcher._listened, 10, "the dispatcher sees the subscriber")
        dispatcher.submit("k0", [9.0, 0, 0, 0, 0, 0])
        wait_for(lambda: len(recorded) == 3, 30, "the heard job recorded")
        wait_for(lambda: len(events) >= 3, 10, "its three events")
    finally:
        subscriber.undeclare()
    mine = [e for e in events if e.event == "job" and e.data["job_id"] == "k0"]
    assert [e.data["state"] for e in mine] == ["queued", "running", "done"]
    assert mine[1].data["worker_id"] == mine[2].data["worker_id"] == "w-seen"
    seqs = [e.seq for e in mine]
    assert seqs == sorted(seqs) and seqs[0] >= 6  # 2 jobs x 3 events went unheard before
    assert worker.poll() is None
