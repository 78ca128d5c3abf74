"""The Evaluator interface between the study loop and whatever runs the exact code.

The loop submits points and receives results as they complete, in any order.
:class:`LocalEvaluator` runs them in-process (tests, benchmarks, the robustness
study); ``altraj.orchestrator.zenoh_evaluator.ZenohEvaluator`` runs them on a worker pool.
Both satisfy the same protocol, so the loop is unchanged between them.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_CM
from altraj.common.failures import FailureClass
from altraj.worker.adapters.base import Adapter, AdapterFailure, split_output


@dataclass(frozen=True)
class EvaluationResult:
    """The outcome of one job: outputs on success, a classified failure otherwise.

    ``y`` is (4,) = (CD, CL, Cm, mdot_air [kg/s]) when ``ok``; ``wall_s`` is the
    worker's wall time for the evaluation [s]; ``adapter`` is the identity of the
    adapter that computed it ("name version config-hash", docs/adapters.md) and
    ``diagnostics`` the extra keys the code reported (JSON scalars).
    """

    job_id: str
    z: NDArray[np.float64]
    y: NDArray[np.float64] | None
    attempt: int = 1
    worker: str = "local"
    wall_s: float = 0.0
    failure_class: FailureClass | None = None
    message: str = ""
    log_tail: str = ""
    adapter: str = ""
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.y is not None


@runtime_checkable
class Evaluator(Protocol):
    """Submit points, receive results as they complete."""

    def submit(self, job_id: str, z: NDArray[np.float64]) -> None:
        """Queue one evaluation of z (6,) under a unique job id."""
        ...

    def results(self, timeout: float | None = None) -> list[EvaluationResult]:
        """Results completed since the last call; waits up to ``timeout`` s for one.

        ``timeout=None`` waits until at least one result is available or nothing
        is pending (then returns an empty list).
        """
        ...

    def pending(self) -> list[str]:
        """Job ids submitted and not yet returned by :meth:`results`."""
        ...

    def idle_slots(self) -> int:
        """How many more jobs could start now without waiting (idle workers + queue room)."""
        ...

    def close(self) -> None: ...


@dataclass
class LocalEvaluator:
    """Evaluates submitted points in-process, one at a time, in submission order.

    ``function`` maps z (6,) -> y (4,), or is an adapter (whose ``evaluate`` then gets
    the job id and attempt, as on a worker); it may raise :class:`AdapterFailure`, and any
    other exception is classified ``permanent`` with its message. A ``transient``
    failure is retried until ``max_attempts`` attempts were made (as the worker pool
    does). ``slots`` is the number of concurrent workers it pretends to have (for
    pool-filling logic). ``calls`` counts every attempt. ``adapter`` is the identity
    recorded with every result (``altraj study --adapter`` passes the adapter's).
    """

    function: Callable[[NDArray[np.float64]], Any] | Adapter
    slots: int = 1
    max_attempts: int = 1
    adapter: str = ""
    _queue: deque[tuple[str, NDArray[np.float64]]] = field(default_factory=deque)
    calls: int = 0

    def submit(self, job_id: str, z: NDArray[np.float64]) -> None:
        self._queue.append((job_id, np.asarray(z, dtype=float).copy()))

    def results(self, timeout: float | None = None) -> list[EvaluationResult]:
        if not self._queue:
            return []
        job_id, z = self._queue.popleft()
        for attempt in range(1, self.max_attempts + 1):
            result = self._attempt(job_id, z, attempt)
            if result.failure_class is not FailureClass.TRANSIENT:
                break
        return [result]

    def _attempt(self, job_id: str, z: NDArray[np.float64], attempt: int) -> EvaluationResult:
        self.calls += 1
        start = time.perf_counter()
        cls, message, log_tail = FailureClass.PERMANENT, "", ""
        try:
            if isinstance(self.function, Adapter):
                out = self.function.evaluate(z, job_id=job_id, attempt=attempt)
            else:
                out = self.function(z)
            y, diagnostics = split_output(out)
            return EvaluationResult(
                job_id,
                z,
                y,
                attempt,
                wall_s=time.perf_counter() - start,
                adapter=self.adapter,
                diagnostics=diagnostics,
            )
        except AdapterFailure as exc:
            cls, message, log_tail = exc.failure_class, exc.message, exc.log_tail
        except Exception as exc:  # the exact code's own error: this point cannot be computed
            message = f"{type(exc).__name__}: {exc}"
        return EvaluationResult(
            job_id,
            z,
            None,
            attempt,
            wall_s=time.perf_counter() - start,
            failure_class=cls,
            message=message,
            log_tail=log_tail,
            adapter=self.adapter,
        )

    def pending(self) -> list[str]:
        return [job_id for job_id, _ in self._queue]

    def idle_slots(self) -> int:
        return max(0, self.slots - len(self._queue))

    def close(self) -> None:
        self._queue.clear()


class ExactModelError(RuntimeError):
    """The exact model failed during a direct integration (the reference)."""


class AdapterProvider:
    """An adapter as the dynamics' :class:`~altraj.orchestrator.core.aero.AeroProvider`:
    the exact model in the loop of the direct reference (``altraj reference
    --adapter``). Each row is one job (ids ``ref-000001``...); a transient failure is
    retried up to ``max_attempts`` times, any other failure ends the integration
    with :class:`ExactModelError` (a direct trajectory cannot skip a point)."""

    def __init__(self, adapter: Adapter, max_attempts: int = 3) -> None:
        self.adapter = adapter
        self.max_attempts = max_attempts
        self.calls = 0

    def _one(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        self.calls += 1
        job_id = f"ref-{self.calls:06d}"
        for attempt in range(1, self.max_attempts + 1):
            try:
                y, _ = split_output(self.adapter.evaluate(z, job_id=job_id, attempt=attempt))
                return y
            except AdapterFailure as exc:
                if exc.failure_class is not FailureClass.TRANSIENT or attempt == self.max_attempts:
                    raise ExactModelError(
                        f"exact model failed ({exc.failure_class}) at z = {z.tolist()}: "
                        f"{exc.message}"
                    ) from None
        raise AssertionError("unreachable")

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) -> (n, 4), one job per row."""
        return np.array([self._one(row) for row in np.atleast_2d(z)])

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) -> (n,) Cm (all four outputs are computed: an exact call is one call)."""
        return self.evaluate(z)[:, IDX_CM]
