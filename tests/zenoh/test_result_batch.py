"""Results that reach the dispatcher together are judged together and applied in order
(orchestrator/dispatcher.py, ``_on_results``): a job finished by one result of a batch
must not be re-queued by a later one (a router and dispatcher in the test process,
127.0.0.1 only; the batch is handed to the results handler as its thread would)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import zenoh
from zenoh_cluster import ResultQuery, serving_one_job

from altraj.common.failures import FailureClass
from altraj.common.keys import StudyKeys
from altraj.common.messages import Ack, Failure, Job, JobRequest, Result, decode, decode_job_reply
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.evaluator import EvaluationResult

pytestmark = pytest.mark.zenoh
KEYS = StudyKeys("s1")
Z = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]


@pytest.fixture
def served() -> Iterator[tuple[Dispatcher, zenoh.Session, list[EvaluationResult]]]:
    """A dispatcher serving one job, x, and a client session that is worker a."""
    with serving_one_job(KEYS, Z, DispatcherConfig(hold_s=5.0)) as served:
        yield served


def _pull(client: zenoh.Session) -> Job:
    request = JobRequest(worker_id="a").encode()
    for reply in client.get(KEYS.jobs, payload=request, timeout=10.0):
        if reply.ok is not None:
            job = decode_job_reply(reply.ok.payload.to_bytes())
            assert isinstance(job, Job), job
            return job
    raise AssertionError("no job")


def test_a_job_finished_in_a_batch_is_not_requeued_by_its_other_leases_failure(
    served: tuple[Dispatcher, zenoh.Session, list[EvaluationResult]],
) -> None:
    """Worker a holds x, asks for work again (its lease is lost, x is re-leased to it
    under a new lease, attempt 2); the old lease's result and the new lease's transient
    failure then arrive in one batch. The first finishes x; the second must not put it
    back in the queue (it did: x was handed out and counted done again), nor count
    the new lease as revoked: its worker returned its result in the same batch."""
    dispatcher, client, recorded = served
    old = _pull(client)
    new = _pull(client)
    assert (new.job_id, new.attempt) == ("x", 2) and new.lease_id != old.lease_id
    final = Result(
        job_id="x", lease_id=old.lease_id, worker_id="a", attempt=1, z=Z, y=[1, 2, 3, 4], wall_s=1
    )
    failure = Failure(failure_class=FailureClass.TRANSIENT, message="node lost")
    transient = Result(
        job_id="x", lease_id=new.lease_id, worker_id="a", attempt=2, z=Z, failure=failure, wall_s=1
    )
    batch = [ResultQuery(final), ResultQuery(transient)]
    with dispatcher._serve:  # as the results thread hands over a batch
        dispatcher._on_results(batch)
    assert [decode(Ack, q.replies[0]).status for q in batch] == ["accepted", "accepted"]
    status = dispatcher.snapshot()
    assert (status.done, status.queued, status.running) == (1, 0, 0)
    assert [r.job_id for r in recorded] == ["x"]
    assert status.revoked == 0  # the new lease ended with its own result in the batch
