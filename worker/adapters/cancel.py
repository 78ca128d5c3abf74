"""Cancelling the job an adapter is running, from another thread.

The worker calls an adapter's optional ``cancel(job_id)`` hook when the orchestrator
revokes the lease of the job it computes (docs/protocol.md, "Cancelled leases"); an
adapter that runs the code in a child process (``command``, the isolated wrapper)
then kills that process and raises :class:`~altraj.worker.adapters.base.JobCancelled`.
:class:`CancelSwitch` is the thread-safe flag between the two threads.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator


class CancelSwitch:
    """Which job an adapter runs now, and whether it was cancelled.

    ``running(job_id)`` brackets one evaluation and yields an event that
    ``cancel(job_id)`` (any thread) sets. A cancel that arrives just before the
    evaluation starts is kept for it: job ids are never reused in a study, and a
    cancelled job is never handed out again.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._job: str | None = None
        self._cancelled_job: str | None = None
        self._event = threading.Event()

    @contextlib.contextmanager
    def running(self, job_id: str) -> Iterator[threading.Event]:
        """The cancel event of the evaluation of ``job_id`` (set if already cancelled)."""
        with self._lock:
            self._job, self._event = job_id, threading.Event()
            if self._cancelled_job == job_id:
                self._event.set()
            event = self._event
        try:
            yield event
        finally:
            with self._lock:
                self._job = None

    def cancel(self, job_id: str) -> None:
        """Cancel ``job_id`` if it runs now (or is about to start)."""
        with self._lock:
            self._cancelled_job = job_id
            if self._job == job_id:
                self._event.set()
