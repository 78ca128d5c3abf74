"""How a worker learns that the lease of the job it computes was revoked.

The orchestrator revokes every other lease of a job once the job is recorded
finished (docs/protocol.md, "Cancelled leases"). A worker learns it two ways:

* at once, from a :class:`~altraj.common.messages.Cancel` put on its cancel key
  ``altraj/<study>/cancel/<worker_id>`` (a put may be lost: the link dropped, the
  subscription was being re-declared after a router restart); a Cancel for no job
  being watched is kept (the last :data:`EARLY_CANCELS`), since the orchestrator
  counts a job running when it sends the lease and its Cancel can arrive before the
  job's watch begins: that job then starts cancelled and is not computed;
* within ``check_s`` seconds, robustly, from a lease check: while a job runs, a get
  on ``altraj/<study>/leases`` every ``check_s`` (the first ``check_s`` after the job
  started) asks whether a result under the lease would still be accepted. No answer
  (the orchestrator restarts) keeps the job running; only an explicit ``Cancel`` for
  the running job's lease cancels it.

On cancellation the adapter's optional ``cancel(job_id)`` hook is called (process
adapters kill their child); an in-process adapter cannot be interrupted safely, so
its call runs to its end and the worker discards its result.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

import zenoh

from altraj.common.keys import StudyKeys
from altraj.common.messages import (
    Cancel,
    Job,
    LeaseCheck,
    MessageError,
    decode,
    decode_lease_reply,
)
from altraj.common.session import undeclare

log = logging.getLogger("altraj.worker")

LEASE_CHECK_S = 10.0  # default interval of the lease checks of a running job [s]
CHECK_TIMEOUT_S = 5.0  # how long one lease check waits for the orchestrator [s]
EARLY_CANCELS = 8  # cancels of no running job kept for a job whose watch has not begun


class Watched:
    """The job being computed, and whether its lease was revoked (``reason`` why); the
    ``with`` context of :meth:`LeaseWatch.watching` (one object a job)."""

    __slots__ = ("_watch", "cancelled", "job", "next_check", "reason")

    def __init__(self, watch: LeaseWatch, job: Job, next_check: float) -> None:
        self._watch = watch
        self.job = job
        self.next_check = next_check  # monotonic time of its next lease check [s]
        self.cancelled = False  # set once, under the watch's lock (no Event: nobody waits)
        self.reason = ""

    def __enter__(self) -> Watched:
        self._watch._set_current(self)
        return self

    def __exit__(self, *_exc: object) -> None:
        self._watch._set_current(None)


class LeaseWatch:
    """Cancel subscription and lease-check thread of one worker (see the module docstring).

    ``on_cancel(job_id)`` is called once, on the thread that learnt it, when the
    running job's lease is revoked (the adapter's cancel hook).
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: StudyKeys,
        worker_id: str,
        on_cancel: Callable[[str], None],
        check_s: float = LEASE_CHECK_S,
    ) -> None:
        if not check_s > 0:
            raise ValueError(f"the lease check interval must be > 0 s, got {check_s}")
        self.session, self.keys, self.worker_id = session, keys, worker_id
        self.check_s = check_s
        self._on_cancel = on_cancel
        self._lock = threading.Lock()
        self._current: Watched | None = None
        # (job id, lease id) of cancels that matched no running job: the orchestrator
        # counts a job running when it sends the lease, so its Cancel can arrive before
        # the job's watch begins (the next lease check would come check_s later)
        self._early: deque[tuple[str, str]] = deque(maxlen=EARLY_CANCELS)
        self._closed = threading.Event()
        self._subscriber = session.declare_subscriber(keys.cancel(worker_id), self._on_put)
        self._thread = threading.Thread(target=self._run, name="altraj-lease-watch", daemon=True)
        self._thread.start()

    def watching(self, job: Job) -> Watched:
        """Watch ``job``'s lease while the ``with`` block computes it (``as``: its
        :class:`Watched`). The thread is not woken: see :meth:`_run`."""
        return Watched(self, job, time.monotonic() + self.check_s)

    def _set_current(self, watched: Watched | None) -> None:
        """Watch ``watched`` (None: no job), cancelled at once if its lease's Cancel
        came before its watch began."""
        with self._lock:
            self._current = watched
            if watched is not None and (ids := (watched.job.job_id, watched.job.lease_id)) in (
                self._early
            ):
                self._early.remove(ids)
                watched.cancelled, watched.reason = True, "lease revoked before the job started"

    def close(self) -> None:
        """Stop the checks and the subscription."""
        self._closed.set()
        self._thread.join()
        undeclare(self._subscriber)

    def _on_put(self, sample: zenoh.Sample) -> None:
        try:
            cancel = decode(Cancel, sample.payload.to_bytes())
        except MessageError as exc:
            log.warning("unreadable cancel: %s", exc.reason)
            return
        self._revoke(cancel)

    def _run(self) -> None:
        """Check the running job's lease when its ``next_check`` comes. A job's start
        does not wake this thread (two thread wake-ups a job would cost as much as the
        rest of a short job's protocol): idle, it looks again every ``check_s``, and a
        job that started meanwhile has its first check ``check_s`` after its start,
        never sooner than the thread's next look, so it is checked on time."""
        while not self._closed.is_set():
            with self._lock:
                watched = self._current
            now = time.monotonic()
            delay = self.check_s if watched is None else watched.next_check - now
            if delay > 0:
                self._closed.wait(delay)  # woken only by close(); the loop re-reads the state
                continue
            assert watched is not None
            if not watched.cancelled:
                self._check(watched.job)
            watched.next_check = time.monotonic() + self.check_s

    def _check(self, job: Job) -> None:
        """One lease check of ``job``; a Cancel answer revokes it."""
        check = LeaseCheck(job_id=job.job_id, lease_id=job.lease_id, worker_id=self.worker_id)
        replies = self.session.get(
            self.keys.leases, payload=check.encode(), timeout=CHECK_TIMEOUT_S
        )
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                answer = decode_lease_reply(reply.ok.payload.to_bytes())
            except MessageError as exc:
                log.warning("unreadable lease check reply: %s", exc.reason)
                continue
            if isinstance(answer, Cancel):
                self._revoke(answer)

    def _revoke(self, cancel: Cancel) -> None:
        """Cancel the running job if ``cancel`` names its lease; else keep it for a job
        whose watch has not begun yet (or it is stale: kept, it matches nothing)."""
        with self._lock:
            watched = self._current
            if watched is None or (watched.job.job_id, watched.job.lease_id) != (
                cancel.job_id,
                cancel.lease_id,
            ):
                self._early.append((cancel.job_id, cancel.lease_id))  # or a stale one
                return
            if watched.cancelled:
                return
            watched.reason = cancel.reason or "lease revoked"
            watched.cancelled = True
        log.warning("job %s cancelled by the orchestrator: %s", cancel.job_id, watched.reason)
        try:
            self._on_cancel(cancel.job_id)
        except Exception:  # the adapter's hook failed: its result is discarded anyway
            log.exception("the adapter's cancel hook failed for job %s", cancel.job_id)
