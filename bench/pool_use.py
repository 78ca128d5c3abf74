"""Where a study's worker time goes: busy, or idle while the loop decides or waits.

``altraj bench speedup`` compares a run's wall time with its ideal (calls / workers x
cost + decisions). The gap is worker-seconds without a job. :class:`PoolSampler`
samples, every ``period_s``, how many jobs are under a lease and whether the study
loop is blocked on results (:class:`WaitTimer` wraps the evaluator's ``results``);
:func:`idle_breakdown` integrates the samples into idle worker-seconds per phase:

* ``doe``: before the first decision (the initial DoE: its points over the workers);
* ``deciding``: the loop is not waiting for results (fit, trajectory, error estimate,
  band, selection, journaling): workers that finish then wait for the next decision;
* ``waiting``: the loop waits for a result while workers are idle: the last decision
  gave them nothing (fewer candidates than idle workers, the budget, or the stop's
  tail, when the loop only collects what is in flight).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

PHASES = ("doe", "deciding", "waiting")


class WaitTimer:
    """An evaluator whose ``results`` calls are timed: :attr:`waiting` is set while the
    loop is blocked in one, :attr:`wait_s` their total [s]. Everything else is the
    wrapped evaluator's."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self.waiting = threading.Event()
        self.wait_s = 0.0

    def results(self, timeout: float | None = None) -> Any:
        start = time.perf_counter()
        self.waiting.set()
        try:
            return self._inner.results(timeout)
        finally:
            self.waiting.clear()
            self.wait_s += time.perf_counter() - start

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


@dataclass(frozen=True)
class Sample:
    t: float  #: perf_counter [s]
    running: int  #: jobs under a lease
    waiting: bool  #: the loop is blocked on results


@dataclass
class PoolSampler:
    """Samples ``running()`` and ``waiting()`` every ``period_s`` [s] on a daemon thread
    from :meth:`start` to :meth:`stop`."""

    running: Callable[[], int]
    waiting: Callable[[], bool]
    period_s: float = 0.01
    samples: list[Sample] = field(default_factory=list)
    _done: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="altraj-pool-sampler", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()

    def _run(self) -> None:
        while not self._done.is_set():
            self.samples.append(Sample(time.perf_counter(), self.running(), self.waiting()))
            self._done.wait(self.period_s)


def idle_breakdown(
    samples: list[Sample], workers: int, start: float, end: float, first_decision: float
) -> dict[str, float]:
    """Idle worker-seconds per phase (module docstring) and ``busy`` worker-seconds over
    [start, end] [s]: each sample holds until the next one (the last until ``end``), the
    one in force at ``start`` from ``start`` on (the first one if none was taken before:
    a sampler thread delayed by load starts late, and that span still counts); idle =
    workers - running, never below 0. With any sample, the four sum to workers x (end -
    start)."""
    out = {phase: 0.0 for phase in (*PHASES, "busy")}
    ordered = sorted(samples, key=lambda s: s.t)
    in_force = [i for i, s in enumerate(ordered) if s.t <= start]
    first = in_force[-1] if in_force else 0
    kept = ordered[first:]
    for i, here in enumerate(kept):
        lo = start if i == 0 else here.t
        hi = min(kept[i + 1].t if i + 1 < len(kept) else end, end)
        if hi <= lo:
            continue
        idle = max(workers - here.running, 0)
        phase = "doe" if lo < first_decision else "waiting" if here.waiting else "deciding"
        out[phase] += idle * (hi - lo)
        out["busy"] += min(here.running, workers) * (hi - lo)
    return out
