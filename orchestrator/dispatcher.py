"""The orchestrator side of the Zenoh job protocol: queue, leases, retries, acks.

Delivery is at-least-once execution, exactly-once recording (docs/protocol.md):

* idle workers pull with a get on ``altraj/<study>/jobs``; a pull is answered with
  a :class:`~altraj.common.messages.Job` (the worker now holds a lease on it) or held up
  to ``hold_s`` and answered :class:`~altraj.common.messages.NoJob`;
* results come back by a get on ``altraj/<study>/results``, answered with an
  :class:`~altraj.common.messages.Ack` only after ``record(results)`` returned, i.e. once
  the caller's store made it durable; results that arrive together are recorded by
  one call (one group commit: one fsync for all) before any is acknowledged; the ack
  may carry the worker's next job;
* only a live, registered worker (its liveliness token is seen) gets a lease: a
  pull from anyone else is held briefly (the token may be on its way), then
  answered NoJob; a lease is an unguessable token bound to the worker that pulled
  it, handed to ``on_lease`` (the store journals it; leases given together in one call)
  before the job goes out;
* a lease ends at the ack, when the worker asks for work again, or when the job's
  deadline passes; the job is then re-queued, up to ``max_attempts`` leases, then
  reported as failed. A worker whose token disappears (a crash, or only the link:
  a router restart) keeps its lease for ``reconnect_grace_s``: back in time, it
  goes on; if not, the job is re-queued;
* a result is recorded once per job id: a second one is a ``duplicate``. A result
  is accepted only under a lease issued for that job to that worker (by this
  dispatcher or, journaled, by a previous one); anything else is ``rejected``. A
  result under a lease that ended (the link dropped, the deadline passed) is still
  accepted while the job is open;
* after a restart, a resumed job whose last lease went to a worker that is still
  alive is left to that worker (its result is on its way) instead of being handed
  out again; it is re-queued, without using an attempt, if that worker is not seen
  within ``reconnect_grace_s`` or asks for other work;
* :meth:`Dispatcher.stop_leasing` (a ``stop`` command, a signal): no lease is given
  from that instant; the running jobs still report.

Threads: pulls are handled on the Python thread that zenoh-python runs the jobs
queryable's callback on (never the Zenoh network threads), so a job goes out
without a further thread hop; results wait on a channel handler drained by one
results thread, which takes every result waiting (up to ``MAX_RESULT_BATCH``) and
answers them together; liveliness, status, control, held pulls and deadlines are
handled on one dispatcher thread. Every handler runs under one lock, so they never
interleave (the protocol logic is sequential); ``record`` may take its time (e.g.
an fsync) without blocking the Zenoh session: the results that arrive meanwhile
wait on the channel and form the next group commit. :meth:`Dispatcher.submit` and the counters are
safe to call from any thread. Progress events are encoded and put only while a
subscriber matches the progress key (their ``seq`` still counts every event); the
study's end also goes on a key of its own (:meth:`Dispatcher.announce_finished`), so
workers need not subscribe to progress. The caller opens and closes the session.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import os
import queue
import secrets
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import zenoh
from numpy.typing import NDArray

from altraj.common.errors import UserError
from altraj.common.keys import StudyKeys
from altraj.common.messages import (
    MAX_MESSAGE_CHARS,
    AckStatus,
    Cancel,
    Control,
    ControlReply,
    DispatcherStatus,
    Finished,
    JobRequest,
    LeaseCheck,
    LeaseLive,
    MessageError,
    NoJob,
    Progress,
    Result,
    Status,
    WorkerStatus,
    ack_json,
    check_job_input,
    decode,
    job_json,
    json_float,
)
from altraj.common.session import undeclare
from altraj.orchestrator.evaluator import EvaluationResult
from altraj.worker.adapters.base import FailureClass

log = logging.getLogger("altraj.dispatcher")

RecordFn = Callable[[Sequence[EvaluationResult]], None]
LeaseFn = Callable[[Sequence[tuple[str, str, str]]], None]  # (job id, lease token, worker id) each
StatusFn = Callable[[], Mapping[str, Any]]
ControlFn = Callable[[], None]
_TICK_S = 0.05  # how often held pulls and lease deadlines are checked
MAX_UNREGISTERED = 256  # pulls of unregistered clients held at once; beyond, refused at once
MAX_STATUS_WORKERS = 200  # workers listed in a status reply (all are counted)
RESULTS_FIFO = 1024  # result queries waiting for the results thread
MAX_RESULT_BATCH = 256  # results answered together (one group commit) at most


class DispatcherError(UserError, RuntimeError):
    """The dispatcher cannot serve this study (e.g. another orchestrator does)."""


@dataclass(frozen=True)
class DispatcherConfig:
    """Timing and retry policy.

    ``lease_s``: a job's deadline after it is handed out [s] (alive is not progress);
    ``max_attempts``: leases per job (lost leases and transient failures count)
    before the job is reported failed; ``hold_s``: how long a pull waits for a job
    before the NoJob answer [s]; ``retry_after_s``: the pause a NoJob asks for [s];
    ``reconnect_grace_s``: how long a worker whose token disappeared keeps its lease,
    and how long a resumed job waits for the live worker of its last lease [s].
    """

    lease_s: float = 600.0
    max_attempts: int = 3
    hold_s: float = 1.0
    retry_after_s: float = 0.0
    reconnect_grace_s: float = 10.0

    def __post_init__(self) -> None:
        if not (0 < self.lease_s < math.inf) or self.hold_s < 0 or self.retry_after_s < 0:
            raise ValueError("lease_s must be finite and > 0, hold_s and retry_after_s >= 0")
        if self.reconnect_grace_s < 0:
            raise ValueError("reconnect_grace_s must be >= 0")
        if self.max_attempts < 1:
            raise ValueError("max_attempts must be at least 1")


class JobState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


@dataclass
class _Job:
    job_id: str
    z: tuple[float, ...]
    attempt: int = 1
    state: JobState = JobState.QUEUED
    lease_id: str | None = None
    worker_id: str | None = None
    deadline: float = 0.0
    leases: dict[str, str] = field(default_factory=dict)  # every lease issued: token -> worker
    # leases whose worker is known to be done with the job (it sent a result under it, or
    # asked for other work): they end without a revocation when the job finishes
    ended: set[str] = field(default_factory=set)
    orphaned_at: float | None = None  # its worker's token disappeared at (monotonic s)


class _LeaseTokens:
    """Unguessable lease tokens: 128 random bits as 32 hex digits each (what
    ``secrets.token_hex(16)`` gives), cut from one ``os.urandom`` draw per
    :data:`TOKENS_PER_DRAW` tokens (a system call per lease cost more than the rest of
    leasing). Not thread-safe: the dispatcher draws under its lock."""

    TOKENS_PER_DRAW = 256

    def __init__(self) -> None:
        self._hex = ""
        self._at = 0

    def draw(self) -> str:
        """The next token, never handed out before."""
        if self._at >= len(self._hex):
            self._hex, self._at = os.urandom(16 * self.TOKENS_PER_DRAW).hex(), 0
        self._at += 32
        return self._hex[self._at - 32 : self._at]


@dataclass
class _Held:
    """A pull waiting for a job."""

    query: zenoh.Query
    worker_id: str
    expires: float


@dataclass
class _Counters:
    done: int = 0
    failed: int = 0
    requeued: int = 0
    rejected: int = 0
    duplicates: int = 0
    revoked: int = 0


@dataclass(frozen=True)
class Rejection:
    """A result that was not recorded, and why (kept for inspection and tests)."""

    job_id: str | None
    worker_id: str | None
    reason: str


@dataclass
class _Verdict:
    status: AckStatus
    reason: str = ""
    final: EvaluationResult | None = None
    job: _Job | None = None


class Dispatcher:
    """Serves one study's jobs to Zenoh workers.

    ``record(results)`` must make final results durable before returning, all of
    them together or none (it runs on the results or the dispatcher thread; an
    exception means "not recorded": the workers are told to retry). ``on_lease(leases)``
    journals (job id, lease token, worker id) triples before they go out. ``status()``
    returns the study's part of the status snapshot (JSON-able; called on the
    dispatcher thread). ``on_control`` maps "pause",
    "resume", "stop" to callbacks run after the dispatcher's own handling.
    Submit the jobs to resume (same ids) before :meth:`start`.
    """

    def __init__(
        self,
        session: zenoh.Session,
        study: str,
        *,
        record: RecordFn,
        status: StatusFn | None = None,
        on_control: Mapping[str, ControlFn] | None = None,
        config: DispatcherConfig | None = None,
        on_lease: LeaseFn | None = None,
    ) -> None:
        self.keys = StudyKeys(study)
        self.config = config or DispatcherConfig()
        self._lease_s_json = json_float(self.config.lease_s)  # in every Job message
        self._session = session
        self._record = record
        self._status = status
        self._on_control = dict(on_control or {})
        self._on_lease = on_lease
        self._epoch = secrets.token_hex(4)
        self._tokens = _LeaseTokens()  # drawn under _lock
        self._started_at = 0.0
        self._lock = threading.Lock()  # the data below; held briefly, never while replying
        self._serve = threading.RLock()  # serialises the handlers; taken before _lock
        self._events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._finished: queue.SimpleQueue[EvaluationResult] = queue.SimpleQueue()
        self._jobs: dict[str, _Job] = {}
        self._queue: deque[str] = deque()
        self._running: dict[str, _Job] = {}  # job id -> job, for the jobs under a lease
        self._running_of: dict[str, dict[str, _Job]] = {}  # worker id -> its running jobs
        self._held: OrderedDict[str, _Held] = OrderedDict()  # worker id -> its pull, oldest first
        self._unregistered: deque[_Held] = deque()  # pulls waiting for their token
        self._live: dict[str, dict[str, Any]] = {}
        self._adopted: dict[str, _Job] = {}  # resumed jobs left to their last lease's worker
        self._paused = False
        self._stopping = False
        self._counters = _Counters()
        self._progress_seq = itertools.count()  # next() is atomic under the GIL: no lock
        self.rejections: deque[Rejection] = deque(maxlen=1000)
        self._declared: list[Any] = []
        self._publisher: zenoh.Publisher | None = None
        self._listened = False  # a subscriber matches the progress key
        # a put on another thread while close() undeclares the publisher is a Zenoh
        # borrow error ("Already borrowed"): the two are serialised by this lock
        self._publish_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._results_thread: threading.Thread | None = None
        self._closed = False

    # -- lifecycle -----------------------------------------------------------------

    def start(self) -> None:
        """Declare the queryables, the liveliness subscriber and the progress publisher."""
        if self._thread is not None:
            raise RuntimeError("dispatcher already started")
        keys, s = self.keys, self._session
        if any(r.ok is not None for r in s.liveliness().get(keys.orchestrator, timeout=1.0)):
            raise DispatcherError(f"another orchestrator already serves study {keys.study!r}")
        self._started_at = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="altraj-dispatcher", daemon=True)
        self._thread.start()
        self._publisher = s.declare_publisher(keys.progress)
        self._listened = self._publisher.matching_status.matching
        results = s.declare_queryable(keys.results, zenoh.handlers.FifoChannel(RESULTS_FIFO))
        self._results_thread = threading.Thread(
            target=self._drain_results, args=(results,), name="altraj-results", daemon=True
        )
        self._results_thread.start()
        self._declared = [
            self._publisher,
            self._publisher.declare_matching_listener(self._on_matching),
            s.declare_queryable(keys.jobs, self._served(self._on_pull)),
            results,
            s.declare_queryable(keys.leases, self._served(self._on_lease_check)),
            s.declare_queryable(keys.status, lambda q: self._events.put(("status", q))),
            s.declare_queryable(keys.control, lambda q: self._events.put(("control", q))),
            s.liveliness().declare_subscriber(keys.workers, self._on_liveliness, history=True),
            s.liveliness().declare_token(keys.orchestrator),
        ]
        log.info("serving study %s (epoch %s)", keys.study, self._epoch)

    def close(self) -> None:
        """Undeclare everything, answer held pulls and stop the thread (idempotent)."""
        with self._publish_lock:
            if self._closed:
                return
            self._closed = True
        for entity in reversed(self._declared):
            undeclare(entity)
        self._declared.clear()
        if self._results_thread is not None:
            self._results_thread.join()  # undeclared: its recv() has returned
        if self._thread is not None:
            self._events.put(("stop", None))
            self._thread.join()

    def __enter__(self) -> Dispatcher:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- the caller's side ---------------------------------------------------------

    def submit(
        self,
        job_id: str,
        z: NDArray[np.float64] | Iterable[float],
        leases: Mapping[str, str] | None = None,
    ) -> None:
        """Queue one evaluation of z (6,) under a unique job id. ``leases`` (token ->
        worker id, in issue order): the journaled leases of a resumed job; their results
        are accepted, and the job is left to the worker of the last one while it lives."""
        job = _Job(job_id, check_job_input(job_id, np.asarray(z, dtype=float).reshape(-1).tolist()))
        job.leases = dict(leases or {})
        with self._lock:
            if job_id in self._jobs:
                raise ValueError(f"job id {job_id!r} was already submitted")
            self._jobs[job_id] = job
            if job.leases and self._thread is None:
                self._adopt_locked(job)
            else:
                self._queue.append(job_id)
            wake = bool(self._held)
        if wake:
            self._events.put(("wake", None))
        self._job_event(job, "queued")

    def take_results(self, timeout: float | None = 0.0) -> list[EvaluationResult]:
        """Final results since the last call; waits up to ``timeout`` s for the first."""
        out: list[EvaluationResult] = []
        try:
            out.append(
                self._finished.get(timeout=timeout) if timeout else self._finished.get_nowait()
            )
        except queue.Empty:
            return out
        while True:
            try:
                out.append(self._finished.get_nowait())
            except queue.Empty:
                return out

    def _adopt_locked(self, job: _Job) -> None:
        """Leave a resumed job to the worker of its last lease (caller holds ``_lock``):
        it is running there, or its result is on its way; see :meth:`_check_adopted`."""
        lease_id, worker_id = list(job.leases.items())[-1]
        for other in list(self._running_of.get(worker_id, {}).values()):
            if other.job_id in self._adopted:  # a worker holds one job: its newest lease
                self._stop_running_locked(other)
                self._adopted.pop(other.job_id)
                other.state, other.lease_id, other.worker_id = JobState.QUEUED, None, None
                self._queue.append(other.job_id)
        self._start_running_locked(job, lease_id, worker_id, time.monotonic() + self.config.lease_s)
        self._adopted[job.job_id] = job

    def _start_running_locked(
        self, job: _Job, lease_id: str, worker_id: str, deadline: float
    ) -> None:
        """``job`` runs under ``lease_id`` on ``worker_id`` until ``deadline`` (monotonic
        s), indexed by job and by worker (caller holds ``_lock``)."""
        job.state, job.lease_id, job.worker_id = JobState.RUNNING, lease_id, worker_id
        job.deadline, job.orphaned_at = deadline, None
        self._running[job.job_id] = job
        self._running_of.setdefault(worker_id, {})[job.job_id] = job

    def _stop_running_locked(self, job: _Job) -> None:
        """Take ``job`` out of the running indexes (its fields stay; caller holds ``_lock``)."""
        if self._running.pop(job.job_id, None) is None or job.worker_id is None:
            return
        mine = self._running_of.get(job.worker_id)
        if mine is not None:
            mine.pop(job.job_id, None)
            if not mine:
                del self._running_of[job.worker_id]

    def stop_leasing(self) -> None:
        """No lease from now on (a stop): held pulls are answered, running jobs report."""
        with self._lock:
            self._stopping = True
        self._events.put(("wake", None))

    def running_count(self) -> int:
        """Jobs under a lease (including resumed ones left to their worker)."""
        with self._lock:
            return len(self._running)

    def queued_count(self) -> int:
        """Jobs waiting for a worker."""
        with self._lock:
            return len(self._queue)

    def idle_workers(self) -> int:
        """Live workers that hold no lease."""
        with self._lock:
            return len(self._live.keys() - self._running_of.keys())

    def snapshot(self) -> DispatcherStatus:
        """Job and worker counters now."""
        with self._lock:
            running = {j.worker_id: j.job_id for j in self._running.values()}
            live = sorted(self._live.items())
            workers = [
                WorkerStatus(worker_id=w, job_id=running.get(w), capabilities=caps)
                for w, caps in live[:MAX_STATUS_WORKERS]  # the reply stays under its cap
            ]
            c = self._counters
            return DispatcherStatus(
                queued=len(self._queue),
                running=len(self._running),
                done=c.done,
                failed=c.failed,
                requeued=c.requeued,
                rejected=c.rejected,
                duplicates=c.duplicates,
                revoked=c.revoked,
                paused=self._paused,
                workers=workers,
                workers_live=len(live),
            )

    def publish_progress(self, event: Mapping[str, Any]) -> None:
        """Publish ``{"event": name, **data}`` on the progress key (loss tolerated)."""
        seq = next(self._progress_seq)
        if self._listened:  # else nobody listens: the event is lost, as pub/sub allows
            self._put_progress(seq, dict(event))

    def _put_progress(self, seq: int, data: dict[str, Any]) -> None:
        """Encode and put event number ``seq`` (``data``: ``{"event": name, **data}``)."""
        publisher = self._publisher
        if publisher is None or self._closed:
            return
        name = str(data.pop("event", "progress"))
        message = Progress(study=self.keys.study, seq=seq, time=time.time(), event=name, data=data)
        with self._publish_lock:  # never while close() undeclares the publisher
            if not self._closed:
                publisher.put(message.encode())

    def announce_finished(self, reason: str) -> None:
        """The study has ended (``reason``: its stop reason): a ``finished`` progress
        event for monitors and a :class:`~altraj.common.messages.Finished` put on the
        finished key, the only key workers listen to for it (pub/sub, may be lost)."""
        self.publish_progress({"event": "finished", "reason": reason})
        message = Finished(study=self.keys.study, reason=reason[:MAX_MESSAGE_CHARS]).encode()
        with self._publish_lock:  # never while close() undeclares the session's entities
            if not self._closed:
                self._session.put(self.keys.finished, message)

    # -- the dispatcher thread -----------------------------------------------------

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self._listened = status.matching

    def _served(
        self, handler: Callable[[zenoh.Query], bool | None]
    ) -> Callable[[zenoh.Query], None]:
        """A queryable callback running ``handler`` under the handler lock, on the
        callback's own thread. The query is dropped afterwards unless ``handler``
        returned True (it keeps the query to answer later); a bug is logged, never raised."""

        def callback(query: zenoh.Query) -> None:
            self._answer([query], lambda: handler(query))

        return callback

    def _answer(self, queries: Sequence[zenoh.Query], handle: Callable[[], bool | None]) -> None:
        """Run ``handle`` for ``queries`` under the handler lock, or refuse them when
        closed; drop them afterwards unless ``handle`` returned True (it keeps them to
        answer later). A bug is logged, never raised."""
        kept = False
        with self._serve:
            try:
                if self._closed:
                    for query in queries:
                        query.reply_err(b"orchestrator stopping")
                else:
                    kept = bool(handle())
            except Exception:
                log.exception(
                    "dispatcher failed handling %d quer%s on %s",
                    len(queries),
                    "y" if len(queries) == 1 else "ies",
                    queries[0].key_expr,
                )
            finally:
                if not kept:
                    for query in queries:
                        query.drop()

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        worker_id = self.keys.worker_id_of(str(sample.key_expr))
        if worker_id is not None:
            self._events.put(
                ("alive" if sample.kind == zenoh.SampleKind.PUT else "gone", worker_id)
            )

    def _run(self) -> None:
        handlers: dict[str, Callable[[Any], None]] = {
            "status": self._on_status,
            "control": self._on_control_query,
            "alive": self._on_alive,
            "gone": self._on_gone,
            "wake": lambda _: self._serve_held(),
        }
        next_tick = 0.0
        while True:
            try:
                kind, payload = self._events.get(timeout=_TICK_S)
            except queue.Empty:
                kind, payload = "tick", None
            if kind == "stop":
                break
            try:
                with self._serve:
                    if kind != "tick":
                        handlers[kind](payload)
                    now = time.monotonic()
                    if now >= next_tick:
                        self._expire(now)
                        next_tick = now + _TICK_S
            except Exception:  # a bug must not kill the service; it is logged in full
                log.exception("dispatcher failed handling %s", kind)
        with self._serve:
            self._drain_on_stop()

    def _drain_on_stop(self) -> None:
        stopping = NoJob(retry_after_s=1.0, reason="orchestrator stopping").encode()
        with self._lock:
            held_pulls = [*self._held.values(), *self._unregistered]
            self._held, self._unregistered = OrderedDict(), deque()
        for held in held_pulls:
            try:
                held.query.reply(self.keys.jobs, stopping)
            except Exception as exc:  # the session may already be closing
                log.debug("could not answer a held pull: %s", exc)
            held.query.drop()
        while True:
            try:
                _, payload = self._events.get_nowait()
            except queue.Empty:
                return
            if isinstance(payload, zenoh.Query):
                payload.drop()

    def _on_pull(self, query: zenoh.Query) -> bool:
        """Answer a pull with a job at once if one is queued, else hold it (returns
        True: :meth:`_served` must not drop a held query)."""
        try:
            request = decode(JobRequest, _payload(query))
        except MessageError as exc:
            log.warning("bad job request: %s", exc.reason)
            query.reply_err(exc.reason.encode())
            return False
        expires = time.monotonic() + self.config.hold_s
        with self._lock:
            registered = request.worker_id in self._live
            if not registered and len(self._unregistered) < MAX_UNREGISTERED:
                self._unregistered.append(_Held(query, request.worker_id, expires))
                return True  # its token may be on its way (_on_alive): wait for it
        if not registered:
            query.reply(self.keys.jobs, _NOT_REGISTERED)
            return False
        self._worker_is_idle(request.worker_id, request.capabilities)
        with self._lock:
            job = None if self._held else self._lease_locked(request.worker_id)
            if job is None:
                self._held[request.worker_id] = _Held(query, request.worker_id, expires)
        if job is not None:
            self._send_job(query, job)
            return False
        self._serve_held()
        return True

    def _worker_is_idle(self, worker_id: str, capabilities: dict[str, Any]) -> None:
        """A worker asks for work: it holds no job, so any lease it has is orphaned (and
        ended: it computes nothing under it). O(1) but for those orphans (on every result)."""
        with self._lock:
            if worker_id in self._live:  # only its liveliness token registers a worker
                self._live[worker_id] = capabilities  # a decoded message's own dict
            orphans = list(self._running_of.get(worker_id, {}).values())
            for job in orphans:
                if job.lease_id is not None:
                    job.ended.add(job.lease_id)
            stale = self._held.pop(worker_id, None)
        if stale is not None:  # a pull that the worker gave up waiting for
            stale.query.drop()
        for job in orphans:
            if self._adopted.pop(job.job_id, None) is not None:  # it never held it
                self._requeue(job, f"worker {worker_id} of its last lease asked for other work")
            else:
                self._lease_lost(job, f"worker {worker_id} asked for work while holding it")

    def _serve_held(self) -> None:
        """Hand queued jobs to held pulls, oldest first."""
        while True:
            with self._lock:
                if not self._held:
                    return
                job = self._lease_locked(next(iter(self._held)))
                if job is None:
                    return
                _, held = self._held.popitem(last=False)
            self._send_job(held.query, job)
            held.query.drop()

    def _send_job(self, query: zenoh.Query, job: _Job) -> None:
        """Answer a pull with a freshly leased job."""
        query.reply(self.keys.jobs, self._job_json(job).encode())
        self._job_event(job, "running")

    def _lease_locked(self, worker_id: str) -> _Job | None:
        """Pop the next queued job and lease it to ``worker_id`` (caller holds ``_lock``)."""
        return self._lease_many_locked([worker_id])[0]

    def _lease_many_locked(self, worker_ids: Sequence[str]) -> list[_Job | None]:
        """Pop the next queued job for each worker and lease it to that worker; the
        leases are journaled by one ``on_lease`` call (a group commit) before any goes
        out. None for a worker that gets no job (caller holds ``_lock``)."""
        picked: list[tuple[_Job, str, str] | None] = []
        for worker_id in worker_ids:
            if not self._queue or self._paused or self._stopping or worker_id not in self._live:
                picked.append(None)
                continue
            lease_id = self._tokens.draw()  # unguessable: a result quotes it
            picked.append((self._jobs[self._queue.popleft()], lease_id, worker_id))
        leases = [p for p in picked if p is not None]
        if leases and self._on_lease is not None:
            try:  # journaled before they go out
                self._on_lease([(job.job_id, lease_id, worker) for job, lease_id, worker in leases])
            except Exception as exc:
                for job, _, _ in reversed(leases):
                    self._queue.appendleft(job.job_id)
                log.error("could not journal %d lease(s), not handed out: %s", len(leases), exc)
                return [None] * len(picked)
        deadline = time.monotonic() + self.config.lease_s
        for job, lease_id, worker_id in leases:
            job.leases[lease_id] = worker_id
            self._start_running_locked(job, lease_id, worker_id, deadline)
        return [None if p is None else p[0] for p in picked]

    def _job_json(self, job: _Job) -> str:
        """The wire message (a :class:`~altraj.common.messages.Job`) of a job just leased."""
        assert job.lease_id is not None
        return job_json(job.job_id, job.z, job.attempt, job.lease_id, self._lease_s_json)

    def _expire(self, now: float) -> None:
        """Answer pulls held too long with NoJob; end the leases whose deadline passed."""
        grace = self.config.reconnect_grace_s
        with self._lock:
            expired = []
            while self._held and (next(iter(self._held.values())).expires <= now or self._stopping):
                expired.append(self._held.popitem(last=False)[1])
            strangers = []
            while self._unregistered and self._unregistered[0].expires <= now:
                strangers.append(self._unregistered.popleft())
            late = [j for j in self._running.values() if j.deadline <= now]
            gone = [
                j
                for j in self._running.values()
                if j.orphaned_at is not None and j.orphaned_at + grace <= now and j.deadline > now
            ]
            unseen = []
            if now >= self._started_at + grace:
                unseen = [j for j in self._adopted.values() if j.worker_id not in self._live]
                for job in unseen:
                    self._adopted.pop(job.job_id)
        if expired:
            reason = "orchestrator stopping" if self._stopping else None
            reason = reason or ("paused" if self._paused else "queue empty")
            no_job = NoJob(
                retry_after_s=self.config.retry_after_s, paused=self._paused, reason=reason
            ).encode()
        for held in expired:
            held.query.reply(self.keys.jobs, no_job)
            held.query.drop()
        for held in strangers:
            held.query.reply(self.keys.jobs, _NOT_REGISTERED)
            held.query.drop()
        for job in late:
            self._lease_lost(
                job, f"deadline of {self.config.lease_s:g} s passed on {job.worker_id}"
            )
        for job in gone:
            self._lease_lost(job, f"worker {job.worker_id} disappeared (not back in {grace:g} s)")
        for job in unseen:
            self._requeue(job, f"worker {job.worker_id} of its last lease is not seen")

    def _on_alive(self, worker_id: str) -> None:
        with self._lock:
            self._live.setdefault(worker_id, {})
            for job in self._running_of.get(worker_id, {}).values():
                job.orphaned_at = None  # back (the link had dropped): the lease goes on
            waiting = [h for h in self._unregistered if h.worker_id == worker_id]
            for held in waiting:
                self._unregistered.remove(held)
        self.publish_progress({"event": "worker", "worker_id": worker_id, "state": "alive"})
        for held in waiting:  # its pull came before its token: serve it now
            if not self._on_pull(held.query):
                held.query.drop()
        self._serve_held()

    def _on_gone(self, worker_id: str) -> None:
        """A token disappeared: a crash, or only the link (a router restart). The worker's
        pulls are dropped; its lease waits ``reconnect_grace_s`` for it (:meth:`_expire`)."""
        now = time.monotonic()
        with self._lock:
            self._live.pop(worker_id, None)
            for job in self._running_of.get(worker_id, {}).values():
                if job.orphaned_at is None:
                    job.orphaned_at = now
            gone_pull = self._held.pop(worker_id, None)
        if gone_pull is not None:
            gone_pull.query.drop()
        self.publish_progress({"event": "worker", "worker_id": worker_id, "state": "gone"})

    def _lease_lost(self, job: _Job, reason: str) -> None:
        """End the current lease of a running job: re-queue it, or fail it when out of
        attempts. Nothing for a job no longer running: a result judged in the same batch
        may have finished it (:meth:`_on_results`), and a finished job is never re-queued."""
        with self._lock:
            if job.state is not JobState.RUNNING:
                return
        log.warning("job %s attempt %d: %s", job.job_id, job.attempt, reason)
        if job.attempt >= self.config.max_attempts:
            self._finish_failed(job, f"gave up after {job.attempt} attempts; last: {reason}")
            return
        with self._lock:
            job.attempt += 1
        self._requeue(job, reason)

    def _requeue(self, job: _Job, reason: str) -> None:
        """Put a running job back at the head of the queue (its leases stay valid)."""
        with self._lock:
            self._stop_running_locked(job)
            job.state, job.lease_id, job.worker_id = JobState.QUEUED, None, None
            job.orphaned_at = None
            self._adopted.pop(job.job_id, None)
            self._queue.appendleft(job.job_id)
            self._counters.requeued += 1
        log.info("job %s re-queued: %s", job.job_id, reason)
        self._job_event(job, "requeued", reason=reason)
        self._serve_held()

    def _finish_failed(self, job: _Job, message: str) -> None:
        result = EvaluationResult(
            job.job_id,
            np.array(job.z),
            None,
            attempt=job.attempt,
            worker=job.worker_id or "",
            failure_class=FailureClass.TRANSIENT,
            message=message,
        )
        try:
            self._record([result])
        except Exception as exc:
            log.error("job %s: could not record its failure: %s", job.job_id, exc)
        self._mark_final(job, result)

    def _mark_final(self, job: _Job, result: EvaluationResult, by_lease: str | None = None) -> None:
        """The job is recorded finished (``by_lease``: the lease its result came under,
        None for a failure decided here): never hand it out again; revoke its other leases
        that have not ended (:attr:`_Job.ended`)."""
        with self._lock:
            if job.state is JobState.QUEUED:  # finished by a lease from before a restart:
                self._queue.remove(job.job_id)  # never hand it out again
            self._stop_running_locked(job)
            job.state = JobState.DONE if result.ok else JobState.FAILED
            self._adopted.pop(job.job_id, None)
            job.lease_id = None
            if result.ok:
                self._counters.done += 1
            else:
                self._counters.failed += 1
            # only leases a worker may still compute under: not the one the result came
            # under, nor one whose worker returned a result or asked for other work
            revoked = {t: w for t, w in job.leases.items() if t != by_lease and t not in job.ended}
            self._counters.revoked += len(revoked)
        self._finished.put(result)
        self._job_event(job, job.state, worker_id=result.worker, message=result.message)
        self._revoke(job, revoked)

    def _revoke(self, job: _Job, leases: Mapping[str, str]) -> None:
        """Tell the workers of ``leases`` (token -> worker id) of a finished job to stop
        computing it. A put may be lost (the link dropped): a worker also learns it
        from its next lease check (:meth:`_on_lease_check`), so a lost put costs at
        most one check interval."""
        if not leases:  # the usual case: one lease, the one its result came under
            return
        reason = f"job {job.job_id} already {job.state.value}"
        for lease_id, worker_id in leases.items():
            cancel = Cancel(job_id=job.job_id, lease_id=lease_id, reason=reason)
            log.info("job %s: lease of worker %s revoked (%s)", job.job_id, worker_id, reason)
            try:
                self._session.put(self.keys.cancel(worker_id), cancel.encode())
            except Exception as exc:  # the session may be closing: the lease check remains
                log.debug("could not put the cancel of job %s: %s", job.job_id, exc)
            self._job_event(job, "revoked", worker_id=worker_id)

    # -- results ---------------------------------------------------------------------

    def _drain_results(self, results: Any) -> None:
        """The results thread: take every result query waiting on the channel (up to
        :data:`MAX_RESULT_BATCH`) and answer them together under the handler lock,
        until the queryable is undeclared."""
        handler = results.handler  # its recv() returns when undeclare() closes it
        while True:
            try:
                batch = [handler.recv()]
                while len(batch) < MAX_RESULT_BATCH and (query := handler.try_recv()) is not None:
                    batch.append(query)
            except zenoh.ZError:  # closed: the dispatcher is closing
                return
            self._answer(batch, functools.partial(self._on_results, batch))

    def _on_results(self, queries: Sequence[zenoh.Query]) -> bool:
        """Answer results that arrived together. Each is validated and judged; the final
        ones are recorded by one ``record`` call (one group commit) and only then is any
        acknowledged; if that call fails, none is (every worker re-sends). The next
        jobs the acks carry are leased together (one ``on_lease`` call). Every query is
        dropped here, right after its answer (returns True: :meth:`_answer` need not)."""
        judged: list[tuple[zenoh.Query, Result, _Verdict]] = []
        claimed: set[str] = set()  # jobs finished by a result of this batch
        for query in queries:
            try:
                result = decode(Result, _payload(query))
            except MessageError as exc:
                self._reject(query, None, None, exc.reason)
                query.drop()
                continue
            verdict = self._judge(result)
            if verdict.final is not None and result.job_id in claimed:
                verdict = _Verdict("duplicate", "job already done")
            if verdict.status == "rejected":
                self._reject(query, result.job_id, result.worker_id, verdict.reason)
                query.drop()
                continue
            if verdict.final is not None:
                claimed.add(result.job_id)
            judged.append((query, result, verdict))
        finals = [verdict.final for _, _, verdict in judged if verdict.final is not None]
        if finals:
            try:
                self._record(finals)
            except Exception as exc:  # not durable: no ack, the workers re-send
                log.error("%d result(s): record failed, not acknowledged: %s", len(finals), exc)
                for query, _, _ in judged:
                    query.reply_err(f"not recorded: {exc}".encode())
                    query.drop()
                return True
        with self._lock:  # before any job is marked final: these leases are not revoked
            for _, result, _ in judged:  # their workers are done with the job
                job = self._jobs.get(result.job_id)
                if job is not None and job.leases.get(result.lease_id) == result.worker_id:
                    job.ended.add(result.lease_id)
        for _, result, verdict in judged:
            if verdict.status == "duplicate":
                log.warning("duplicate result job=%s worker=%s", result.job_id, result.worker_id)
                with self._lock:
                    self._counters.duplicates += 1
            if verdict.final is not None and verdict.job is not None:
                self._mark_final(verdict.job, verdict.final, result.lease_id)
            elif verdict.job is not None:  # transient failure with attempts left
                self._lease_lost(verdict.job, verdict.reason)
        next_jobs = self._lease_to_senders([result for _, result, _ in judged])
        for query, result, verdict in judged:
            ack = ack_json(result.job_id, verdict.status, verdict.reason, next_jobs.get(id(result)))
            query.reply(self.keys.results, ack)
            query.drop()  # at once: the reply's end goes out with it, not in another send
        return True

    def _lease_to_senders(self, results: Sequence[Result]) -> dict[int, str]:
        """Lease a next job to each worker that asked for one with its result (the last
        result of a worker in the batch carries it), the leases journaled together;
        ``id(result)`` -> the job's wire message."""
        wanting = {r.worker_id: r for r in results if r.want_job}
        for result in wanting.values():
            self._worker_is_idle(result.worker_id, result.capabilities)
        with self._lock:
            jobs = self._lease_many_locked(list(wanting))
        out = {}
        for result, job in zip(wanting.values(), jobs, strict=True):
            if job is not None:
                self._job_event(job, "running")
                out[id(result)] = self._job_json(job)
        return out

    def _judge(self, result: Result) -> _Verdict:
        """Decide what a result means for its job (no side effect besides reading state)."""
        with self._lock:
            job = self._lease_standing_locked(result.job_id, result.lease_id, result.worker_id)
            if isinstance(job, _Verdict):
                return job
            if result.z != job.z:
                return _Verdict("rejected", "z does not match the job's input")
            current = job.lease_id == result.lease_id and job.worker_id == result.worker_id
            failure = result.failure
            retry = job.attempt < self.config.max_attempts
            if failure is not None and failure.failure_class is FailureClass.TRANSIENT and retry:
                reason = f"transient failure, job re-queued: {failure.message}"  # record nothing
                return _Verdict("accepted", reason, job=job if current else None)
        return _Verdict("accepted", final=_evaluation_result(result, job.z), job=job)

    def _lease_standing_locked(self, job_id: str, lease_id: str, worker_id: str) -> _Job | _Verdict:
        """The job, if a result under ``lease_id`` from ``worker_id`` would be accepted
        as far as the lease goes; else the verdict saying why not: an unknown job, a job
        already finished, or a lease not issued for this job to this worker. Shared by
        :meth:`_judge` and :meth:`_on_lease_check` (caller holds ``_lock``)."""
        job = self._jobs.get(job_id)
        if job is None:
            return _Verdict("rejected", "unknown job id")
        if job.state in (JobState.DONE, JobState.FAILED):
            return _Verdict("duplicate", f"job already {job.state.value}")
        if job.leases.get(lease_id) != worker_id:
            return _Verdict("rejected", "no such lease of this job for this worker")
        return job

    def _reject(
        self, query: zenoh.Query, job_id: str | None, worker_id: str | None, reason: str
    ) -> None:
        log.warning("rejected result job=%s worker=%s: %s", job_id, worker_id, reason)
        with self._lock:
            self._counters.rejected += 1
        self.rejections.append(Rejection(job_id, worker_id, reason))
        reason = reason[:MAX_MESSAGE_CHARS]
        query.reply(self.keys.results, ack_json(job_id, "rejected", reason))
        self.publish_progress(
            {"event": "rejected", "job_id": job_id, "worker_id": worker_id, "reason": reason}
        )

    def _on_lease_check(self, query: zenoh.Query) -> None:
        """Answer a worker's lease check: :class:`LeaseLive` while a result under the
        lease would be accepted (its job is open and the lease was issued for it to that
        worker), else :class:`Cancel` (no side effect either way)."""
        try:
            check = decode(LeaseCheck, _payload(query))
        except MessageError as exc:
            query.reply_err(exc.reason.encode())
            return
        with self._lock:
            standing = self._lease_standing_locked(check.job_id, check.lease_id, check.worker_id)
        reply: LeaseLive | Cancel = (
            Cancel(job_id=check.job_id, lease_id=check.lease_id, reason=standing.reason)
            if isinstance(standing, _Verdict)
            else LeaseLive(job_id=check.job_id, lease_id=check.lease_id)
        )
        query.reply(self.keys.leases, reply.encode())

    # -- status and control ----------------------------------------------------------

    def _on_status(self, query: zenoh.Query) -> None:
        study: dict[str, Any] = {}
        if self._status is not None:
            try:
                study = dict(self._status())
            except Exception as exc:
                study = {"error": f"status unavailable: {exc}"}
        status = Status(
            study=self.keys.study, time=time.time(), dispatcher=self.snapshot(), study_status=study
        )
        query.reply(self.keys.status, status.encode())
        query.drop()

    def _on_control_query(self, query: zenoh.Query) -> None:
        try:
            control = decode(Control, _payload(query))
        except MessageError as exc:
            query.reply_err(exc.reason.encode())
            query.drop()
            return
        with self._lock:
            if control.command in ("pause", "resume"):
                self._paused = control.command == "pause"
            self._stopping = self._stopping or control.command == "stop"
        ok, message = True, ""
        callback = self._on_control.get(control.command)
        if callback is not None:
            try:
                callback()
            except Exception as exc:
                ok, message = False, f"{control.command} failed: {exc}"
        log.info("control %s (%s)", control.command, control.reason or "no reason given")
        reply = ControlReply(command=control.command, ok=ok, paused=self._paused, message=message)
        query.reply(self.keys.control, reply.encode())
        query.drop()
        self.publish_progress({"event": "control", "command": control.command, "ok": ok})
        self._serve_held()

    def _job_event(self, job: _Job, state: str, **extra: Any) -> None:
        """A job's state change: numbered always, built only while someone listens
        (three a job, on the results thread)."""
        seq = next(self._progress_seq)
        if self._listened:
            event = {"event": "job", "job_id": job.job_id, "state": str(state)}
            self._put_progress(
                seq, {**event, "attempt": job.attempt, "worker_id": job.worker_id, **extra}
            )


_NOT_REGISTERED = NoJob(
    retry_after_s=1.0, reason="not a registered worker: declare the liveliness token first"
).encode()


def _payload(query: zenoh.Query) -> bytes | None:
    payload = query.payload  # each read of the attribute builds a new object
    return None if payload is None else payload.to_bytes()


def _evaluation_result(result: Result, z: tuple[float, ...]) -> EvaluationResult:
    failure = result.failure
    return EvaluationResult(
        result.job_id,
        np.array(z),
        None if result.y is None else np.array(result.y),
        attempt=result.attempt,
        worker=result.worker_id,
        wall_s=result.wall_s,
        failure_class=None if failure is None else failure.failure_class,
        message="" if failure is None else failure.message,
        log_tail="" if failure is None else failure.log_tail,
        adapter=str(result.capabilities.get("adapter_id", "")),
        diagnostics=dict(result.diagnostics),
    )
