"""Lease bookkeeping of the dispatcher (orchestrator/dispatcher.py) seen from a worker's
side: which leases a finished job revokes, a journal failure (``on_lease``) in the
middle of a results batch, and lease checks across an orchestrator restart. A router
and dispatcher in the test process, client sessions as the workers, 127.0.0.1 only;
results and lease checks go through real gets."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import pytest
import zenoh
from zenoh_cluster import ResultQuery, free_endpoint, wait_for

from altraj.common.failures import FailureClass
from altraj.common.keys import StudyKeys
from altraj.common.messages import (
    Ack,
    Cancel,
    Failure,
    Job,
    JobRequest,
    LeaseCheck,
    LeaseLive,
    Result,
    decode,
    decode_job_reply,
    decode_lease_reply,
)
from altraj.common.session import client_transport, open_session, router_transport
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.evaluator import EvaluationResult

pytestmark = pytest.mark.zenoh
KEYS = StudyKeys("s1")
Y = (1.0, 2.0, 3.0, 4.0)


def _z(i: int) -> tuple[float, ...]:
    return (float(i), 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass
class Journal:
    """The dispatcher's ``record`` and ``on_lease``, kept in memory; ``fail_leases``
    makes the next ``on_lease`` calls raise (a full disk)."""

    recorded: list[EvaluationResult] = field(default_factory=list)
    leases: list[tuple[str, str, str]] = field(default_factory=list)
    fail_leases: int = 0

    def record(self, results: Sequence[EvaluationResult]) -> None:
        self.recorded.extend(results)

    def leased(self, leases: Sequence[tuple[str, str, str]]) -> None:
        if self.fail_leases > 0:
            self.fail_leases -= 1
            raise OSError("no space left on device")
        self.leases.extend(leases)


class Worker:
    """A client session with a liveliness token, speaking the protocol by hand; it
    keeps the cancels put on its cancel key."""

    def __init__(self, endpoint: str, worker_id: str) -> None:
        self.id = worker_id
        self.session = open_session(client_transport((endpoint,)))
        self.cancels: list[Cancel] = []
        self._subscriber = self.session.declare_subscriber(
            KEYS.cancel(worker_id),
            lambda s: self.cancels.append(decode(Cancel, s.payload.to_bytes())),
        )
        self._token = self.session.liveliness().declare_token(KEYS.worker(worker_id))

    def _get(self, key: str, payload: bytes) -> bytes:
        for reply in self.session.get(key, payload=payload, timeout=10.0):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        raise AssertionError(f"no answer on {key}")

    def pull(self) -> Job:
        reply = decode_job_reply(self._get(KEYS.jobs, JobRequest(worker_id=self.id).encode()))
        assert isinstance(reply, Job), reply
        return reply

    def result(self, job: Job, *, want_job: bool = False, transient: bool = False) -> Result:
        outcome = (
            {"failure": Failure(failure_class=FailureClass.TRANSIENT, message="node lost")}
            if transient
            else {"y": Y}
        )
        return Result(
            job_id=job.job_id, lease_id=job.lease_id, worker_id=self.id, attempt=job.attempt,
            z=job.z, wall_s=0.1, want_job=want_job, **outcome,
        )  # fmt: skip

    def send(self, job: Job, **kw: bool) -> Ack:
        return decode(Ack, self._get(KEYS.results, self.result(job, **kw).encode()))

    def check(self, job_id: str, lease_id: str) -> LeaseLive | Cancel:
        check = LeaseCheck(job_id=job_id, lease_id=lease_id, worker_id=self.id)
        return decode_lease_reply(self._get(KEYS.leases, check.encode()))

    def close(self) -> None:
        self._token.undeclare()
        self._subscriber.undeclare()
        self.session.close()


@contextmanager
def _router(endpoint: str) -> Iterator[zenoh.Session]:
    router = open_session(router_transport((endpoint,)))
    try:
        yield router
    finally:
        router.close()


@contextmanager
def _dispatcher(
    router: zenoh.Session,
    journal: Journal,
    jobs: int,
    config: DispatcherConfig | None = None,
    resumed: dict[str, dict[str, str]] | None = None,
) -> Iterator[Dispatcher]:
    """A dispatcher of jobs j0..j<jobs-1> (``resumed``: job id -> its journaled leases)."""
    dispatcher = Dispatcher(
        router,
        KEYS.study,
        record=journal.record,
        on_lease=journal.leased,
        config=config or DispatcherConfig(hold_s=0.2),
    )
    for i in range(jobs):
        dispatcher.submit(f"j{i}", _z(i), leases=(resumed or {}).get(f"j{i}"))
    dispatcher.start()
    try:
        yield dispatcher
    finally:
        dispatcher.close()


@pytest.fixture
def cluster() -> Iterator[Callable[..., tuple[Dispatcher, Journal, list[Worker]]]]:
    """``cluster(jobs, workers, config)``: a router, a dispatcher and worker sessions
    a, b, ... (all closed after the test), once the dispatcher sees every worker."""
    endpoint = free_endpoint()
    stack: list[Callable[[], None]] = []

    def start(
        jobs: int, workers: int, config: DispatcherConfig | None = None
    ) -> tuple[Dispatcher, Journal, list[Worker]]:
        journal = Journal()
        router_cm = _router(endpoint)
        router = router_cm.__enter__()
        stack.append(lambda: router_cm.__exit__(None, None, None))
        dispatcher_cm = _dispatcher(router, journal, jobs, config)
        dispatcher = dispatcher_cm.__enter__()
        stack.append(lambda: dispatcher_cm.__exit__(None, None, None))
        clients = [Worker(endpoint, "abcdefgh"[i]) for i in range(workers)]
        stack.extend(c.close for c in clients)
        wait_for(lambda: dispatcher.snapshot().workers_live == workers, 10, "the workers")
        return dispatcher, journal, clients

    yield start
    for close in reversed(stack):
        close()


def _settle() -> None:
    """Give a cancel put (pub/sub, no answer to wait for) time to arrive."""
    time.sleep(0.3)


def test_a_lease_its_worker_gave_up_is_not_revoked_when_the_job_finishes(cluster) -> None:
    """Worker a takes j0 and asks for work again: its first lease ended (it computes
    nothing under it), j0 is re-leased to it, and its result under the new lease
    finishes j0. No lease was revoked: the counter stays 0 and no cancel is put (it
    counted the ended lease and put a cancel for it)."""
    dispatcher, journal, (a,) = cluster(1, 1)
    first = a.pull()
    second = a.pull()
    assert (second.job_id, second.attempt) == ("j0", 2) and second.lease_id != first.lease_id
    assert a.send(second).status == "accepted"
    _settle()
    assert dispatcher.snapshot().revoked == 0 and a.cancels == []
    assert [r.job_id for r in journal.recorded] == ["j0"]


def test_a_lease_that_returned_a_transient_failure_is_not_revoked(cluster) -> None:
    """A transient failure under a's lease re-queues j0 and its ack hands j0 back to a
    under a new lease; the second attempt finishes it. The first lease ended with its
    result: nothing is revoked."""
    dispatcher, _, (a,) = cluster(1, 1)
    ack = a.send(a.pull(), want_job=True, transient=True)
    assert ack.status == "accepted" and ack.job is not None and ack.job.attempt == 2
    assert a.send(ack.job).status == "accepted"
    _settle()
    status = dispatcher.snapshot()
    assert (status.done, status.requeued, status.revoked) == (1, 1, 0) and a.cancels == []


def test_a_lease_past_its_deadline_is_revoked_when_another_finishes_the_job(cluster) -> None:
    """The counter still counts a lease its worker may still compute under: a's lease
    passes its deadline, j0 goes to b, b's result finishes it; a's lease is revoked
    (counted once, a cancel put on a's key naming it)."""
    dispatcher, _, (a, b) = cluster(1, 2, DispatcherConfig(lease_s=0.5, hold_s=0.2))
    stale = a.pull()
    wait_for(lambda: dispatcher.snapshot().requeued == 1, 10, "the deadline to pass")
    assert b.send(b.pull()).status == "accepted"
    wait_for(lambda: bool(a.cancels), 10, "the cancel of a's lease")
    assert dispatcher.snapshot().revoked == 1
    assert [(c.job_id, c.lease_id) for c in a.cancels] == [("j0", stale.lease_id)]
    assert isinstance(a.check("j0", stale.lease_id), Cancel)


def test_a_lease_journal_failure_in_a_results_batch_loses_no_result_and_no_job(
    cluster,
) -> None:
    """Two results that each ask for the next job are answered as one batch while the
    lease journal fails (``on_lease`` raises): both results are recorded and
    acknowledged, the acks carry no job (a lease that is not journaled never goes out),
    the jobs stay queued in order; once the journal works again the next pulls get
    them and every job is recorded exactly once."""
    dispatcher, journal, (a, b) = cluster(4, 2)
    held = {a: a.pull(), b: b.pull()}
    batch = [ResultQuery(w.result(job, want_job=True)) for w, job in held.items()]
    journal.fail_leases = 1
    with dispatcher._serve:  # as the results thread hands over a batch
        dispatcher._on_results(batch)
    acks = [decode(Ack, q.replies[0]) for q in batch]
    assert [(ack.job_id, ack.status, ack.job) for ack in acks] == [
        ("j0", "accepted", None),
        ("j1", "accepted", None),
    ]
    assert sorted(r.job_id for r in journal.recorded) == ["j0", "j1"]
    status = dispatcher.snapshot()
    assert (status.done, status.queued, status.running) == (2, 2, 0)
    assert [lease[0] for lease in journal.leases] == ["j0", "j1"]
    later = {a: a.pull(), b: b.pull()}  # the journal works again
    assert [job.job_id for job in later.values()] == ["j2", "j3"]
    assert all(w.send(job).status == "accepted" for w, job in later.items())
    assert sorted(r.job_id for r in journal.recorded) == ["j0", "j1", "j2", "j3"]
    status = dispatcher.snapshot()
    assert (status.done, status.queued, status.running, status.requeued) == (4, 0, 0, 0)


def test_lease_checks_follow_the_journaled_leases_across_an_orchestrator_restart() -> None:
    """Worker c's lease of j0 passes its deadline and j0 goes to a; the orchestrator
    then stops and a new one resumes from the journaled leases. a's lease watch
    (checking every 0.2 s) keeps j0 running through the gap (no answer is not a
    cancel) and after it (its lease is live again: j0 is left to a); a lease check
    for a lease not issued to the asker is refused. c's late result under its
    journaled lease is accepted by the new orchestrator, which then revokes a's lease:
    a's watch cancels j0, counted as one revoked lease."""
    from altraj.worker.lease_watch import LeaseWatch

    endpoint = free_endpoint()
    journal = Journal()
    router = open_session(router_transport((endpoint,)))
    a, c = Worker(endpoint, "a"), Worker(endpoint, "c")
    cancelled: list[str] = []
    watch = LeaseWatch(a.session, KEYS, "a", cancelled.append, check_s=0.2)
    try:
        config = DispatcherConfig(lease_s=0.5, hold_s=0.2)
        with _dispatcher(router, journal, 2, config) as first:
            wait_for(lambda: first.snapshot().workers_live == 2, 10, "the workers")
            late = c.pull()
            wait_for(lambda: first.snapshot().requeued == 1, 10, "c's deadline to pass")
            job = a.pull()
            assert job.job_id == late.job_id == "j0"
        leases: dict[str, dict[str, str]] = {}
        for job_id, lease_id, worker_id in journal.leases:
            leases.setdefault(job_id, {})[lease_id] = worker_id
        assert leases == {"j0": {late.lease_id: "c", job.lease_id: "a"}}
        with watch.watching(job) as watched:
            router.close()  # the orchestrator's process is gone
            time.sleep(0.6)  # checks with no orchestrator: no answer, j0 runs on
            assert not watched.cancelled
            router = open_session(router_transport((endpoint,)))
            grace = DispatcherConfig(hold_s=0.2, reconnect_grace_s=60.0)  # slow reconnects
            with _dispatcher(router, journal, 2, grace, resumed=leases) as second:
                wait_for(lambda: second.snapshot().workers_live == 2, 30, "the workers back")
                assert second.snapshot().running == 1  # j0, left to a
                time.sleep(0.6)  # checks answered by the new orchestrator: live
                assert not watched.cancelled
                assert isinstance(a.check("j0", job.lease_id), LeaseLive)
                assert isinstance(c.check("j0", late.lease_id), LeaseLive)
                assert isinstance(c.check("j0", job.lease_id), Cancel)  # a's, not c's
                assert isinstance(a.check("j1", job.lease_id), Cancel)  # not j1's
                assert c.send(late).status == "accepted"
                # the watch sets the flag, then calls the cancel hook outside its lock
                wait_for(lambda: watched.cancelled and cancelled, 10, "a's lease revoked")
                assert cancelled == ["j0"]
                assert isinstance(a.check("j0", job.lease_id), Cancel)
                status = second.snapshot()
                assert (status.done, status.revoked, status.running) == (1, 1, 0)
    finally:
        watch.close()
        a.close()
        c.close()
        router.close()
    assert [r.job_id for r in journal.recorded] == ["j0"]


def test_a_cancel_that_comes_before_its_jobs_watch_begins_still_cancels_it() -> None:
    """The orchestrator counts a job running when it sends the lease, so the lease's
    Cancel can reach the worker before the job's watch begins. The watch keeps it: the
    job is cancelled as its watch begins (the next lease check would come check_s, here
    60 s, later); a job under another lease is not."""
    from altraj.worker.lease_watch import LeaseWatch

    endpoint = free_endpoint()
    router = open_session(router_transport((endpoint,)))
    a = Worker(endpoint, "a")
    watch = LeaseWatch(a.session, KEYS, "a", lambda _: None, check_s=60.0)
    z = (0.5,) * 6
    early = Job(job_id="j0", z=z, attempt=1, lease_id="L-early", lease_s=60.0)
    other = Job(job_id="j1", z=z, attempt=1, lease_id="L-other", lease_s=60.0)
    try:
        revoke = Cancel(job_id="j0", lease_id="L-early", reason="job j0 already done")
        deadline = time.monotonic() + 10
        while not a.cancels:  # until the worker's session has it (the watch's too)
            router.put(KEYS.cancel("a"), revoke.encode())
            assert time.monotonic() < deadline, "the cancel never reached the worker"
            time.sleep(0.1)

        def begins_cancelled(job: Job) -> bool:
            with watch.watching(job) as watched:
                return watched.cancelled

        wait_for(lambda: begins_cancelled(early), 10, "the early cancel applied")
        assert not begins_cancelled(other)
    finally:
        watch.close()
        a.close()
        router.close()
