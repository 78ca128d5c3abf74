"""The :class:`~altraj.orchestrator.evaluator.Evaluator` protocol on top of the Zenoh dispatcher.

The study loop sees the same interface as with
:class:`~altraj.orchestrator.evaluator.LocalEvaluator`; the points run on whatever
workers pull them. Durability is the dispatcher's ``record`` callback: a result
returned by :meth:`ZenohEvaluator.results` has already been recorded.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from altraj.orchestrator.dispatcher import Dispatcher
from altraj.orchestrator.evaluator import EvaluationResult

_POLL_S = 0.2  # how often an unbounded wait re-checks that something is pending


class ZenohEvaluator:
    """Evaluates submitted points on the worker pool served by ``dispatcher``.

    ``queue_allowance`` is how many jobs may wait in the queue beyond the idle
    workers (a small number keeps a worker busy between the loop's decisions).
    The evaluator does not own the dispatcher's session; :meth:`close` closes the
    dispatcher.
    """

    def __init__(self, dispatcher: Dispatcher, *, queue_allowance: int = 0) -> None:
        if queue_allowance < 0:
            raise ValueError("queue_allowance must be >= 0")
        self.dispatcher = dispatcher
        self.queue_allowance = queue_allowance
        self._pending: dict[str, None] = {}  # insertion-ordered set
        self._lock = threading.Lock()

    def submit(
        self, job_id: str, z: NDArray[np.float64], leases: Mapping[str, str] | None = None
    ) -> None:
        """Queue one evaluation of z (6,) under a unique job id (``leases``: a resumed
        job's journaled leases, see :meth:`Dispatcher.submit`)."""
        with self._lock:
            self._pending[job_id] = None
        try:
            self.dispatcher.submit(job_id, z, leases)
        except Exception:
            with self._lock:
                self._pending.pop(job_id, None)
            raise

    def results(self, timeout: float | None = None) -> list[EvaluationResult]:
        """Results completed since the last call; waits up to ``timeout`` s for one.

        ``timeout=None`` waits until a result arrives or nothing is pending.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if deadline is None:
                if not self.pending():
                    return self._take(0.0)
                wait = _POLL_S
            else:
                wait = max(0.0, deadline - time.monotonic())
            found = self._take(wait)
            if found or (deadline is not None and time.monotonic() >= deadline):
                return found

    def _take(self, wait: float) -> list[EvaluationResult]:
        found = self.dispatcher.take_results(wait)
        with self._lock:
            for result in found:
                self._pending.pop(result.job_id, None)
        return found

    def pending(self) -> list[str]:
        """Job ids submitted and not yet returned by :meth:`results`."""
        with self._lock:
            return list(self._pending)

    def idle_slots(self) -> int:
        """Idle live workers plus the queue allowance, minus the jobs already queued."""
        d = self.dispatcher
        return max(0, d.idle_workers() + self.queue_allowance - d.queued_count())

    def running(self) -> int:
        """Jobs under a lease now (a stop waits for these only)."""
        return self.dispatcher.running_count()

    def stop_leasing(self) -> None:
        """Hand out no more jobs (a stop)."""
        self.dispatcher.stop_leasing()

    def close(self) -> None:
        """Close the dispatcher (its held pulls are answered, its keys undeclared)."""
        self.dispatcher.close()
