"""The worker-time breakdown of ``altraj bench speedup`` (bench/pool_use.py)."""

from __future__ import annotations

import threading
import time

import pytest

from altraj.bench.pool_use import PoolSampler, Sample, WaitTimer, idle_breakdown


def test_idle_worker_seconds_are_split_by_what_the_loop_was_doing() -> None:
    # 4 workers over [0, 10): DoE until 2 (1 running), deciding 2-5 (3 running),
    # waiting 5-9 (2 running), waiting 9-10 (4 running, nobody idle)
    samples = [
        Sample(0.0, 1, True),
        Sample(2.0, 3, False),
        Sample(5.0, 2, True),
        Sample(9.0, 4, True),
        Sample(11.0, 0, True),  # after the end: not counted
    ]
    out = idle_breakdown(samples, 4, start=0.0, end=10.0, first_decision=2.0)
    assert out == pytest.approx({"doe": 6.0, "deciding": 3.0, "waiting": 8.0, "busy": 23.0})
    assert sum(out.values()) == pytest.approx(4 * 10.0)  # every worker-second once


def test_more_running_than_workers_counts_nobody_idle() -> None:
    out = idle_breakdown([Sample(0.0, 6, False)], 4, start=0.0, end=1.0, first_decision=0.0)
    assert out == {"doe": 0.0, "deciding": 0.0, "waiting": 0.0, "busy": 4.0}


def test_the_span_before_the_first_sample_counts_from_the_start() -> None:
    # a sampler that started 0.5 s late (load) and one that started before the run
    late = idle_breakdown([Sample(0.5, 1, False)], 2, start=0.0, end=2.0, first_decision=0.0)
    assert late == pytest.approx({"doe": 0.0, "deciding": 2.0, "waiting": 0.0, "busy": 2.0})
    early = [Sample(-1.0, 2, True), Sample(1.0, 0, False)]
    out = idle_breakdown(early, 2, start=0.0, end=2.0, first_decision=0.0)
    assert out == pytest.approx({"doe": 0.0, "deciding": 2.0, "waiting": 0.0, "busy": 2.0})


class _SlowEvaluator:
    slots = 3

    def results(self, timeout: float | None = None) -> list[int]:
        time.sleep(timeout or 0.0)
        return [1]


def test_the_wait_timer_times_results_and_passes_the_rest_through() -> None:
    timer = WaitTimer(_SlowEvaluator())
    sampler = PoolSampler(lambda: 2, timer.waiting.is_set, period_s=0.005)
    sampler.start()
    assert timer.results(0.2) == [1]
    time.sleep(0.05)
    sampler.stop()
    seen = [s.waiting for s in sampler.samples]
    assert 0.2 <= timer.wait_s < 0.5
    assert timer.slots == 3 and not timer.waiting.is_set()
    assert True in seen and seen[-1] is False  # set during the call, cleared after
    assert all(s.running == 2 for s in sampler.samples)
    assert not any(t.name == "altraj-pool-sampler" for t in threading.enumerate())
