"""Stagnation rule (paper Sec. 3.4) and the budget on synthetic trajectory sequences."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from altraj.orchestrator.config import StopConfig
from altraj.orchestrator.core.stop_rules import LoopState, decide, make_stop_rule
from altraj.orchestrator.core.stopping import StagnationMonitor, StopDecision


def stop_decision(monitor: StagnationMonitor, evaluations: int, config: StopConfig) -> StopDecision:
    """The loop's decision for the configured rule with no band."""
    return decide(make_stop_rule(config), LoopState(monitor, evaluations), config)


GRID = np.linspace(0.0, 1.0, 11)


def trajectory(level: float) -> np.ndarray:
    """(11, 2) states: a constant column ``level`` and a ramp scaled by it."""
    return np.column_stack([np.full_like(GRID, level), level * (1.0 + GRID)])


def geometric(n: int, ratio: float = 0.5) -> list[float]:
    return [1.0 + ratio**i for i in range(n)]


def expected_change(levels: list[float], n: int, window: int) -> float:
    """For trajectory(level), every column's normalised difference is |a_n - a_m| / a_n."""
    return float(
        np.mean([abs(levels[n] - levels[n - q]) / levels[n] for q in range(1, window + 1)])
    )


def test_change_is_infinite_until_window_earlier_trajectories_exist() -> None:
    monitor = StagnationMonitor(tolerance=1e-3, window=3, patience=2)
    levels = geometric(6)
    changes = [monitor.update(trajectory(a)) for a in levels]
    assert changes[:3] == [math.inf] * 3
    np.testing.assert_allclose(changes[3:], [expected_change(levels, n, 3) for n in (3, 4, 5)])


def test_converging_sequence_stops_after_exactly_patience_iterations_below_tolerance() -> None:
    tolerance, window, patience = 1e-3, 5, 5
    levels = geometric(40)
    below = [expected_change(levels, n, window) < tolerance for n in range(window, 40)]
    first_below = window + below.index(True)
    stop_at = first_below + patience - 1  # iteration index at which the count reaches patience
    monitor = StagnationMonitor(tolerance, window, patience)
    for n, a in enumerate(levels[: stop_at + 1]):
        assert not monitor.stopped, f"stopped early at iteration {n}"
        monitor.update(trajectory(a))
        assert monitor.below == max(0, n - first_below + 1)
    assert monitor.stopped
    assert first_below > window  # the case is not trivial: it starts above tolerance


def test_oscillating_sequence_never_stops() -> None:
    monitor = StagnationMonitor(tolerance=1e-2, window=5, patience=3)
    for n in range(60):
        monitor.update(trajectory(1.0 + 0.1 * (-1) ** n))
    assert not monitor.stopped and monitor.below == 0
    assert monitor.last_change > 1e-2


def test_a_jump_resets_the_count() -> None:
    monitor = StagnationMonitor(tolerance=1e-6, window=1, patience=3)
    for level in [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]:
        monitor.update(trajectory(level))
    # changes: inf, 0, 0, 0.5, 0, 0 -> two below after the jump, not three
    assert monitor.below == 2 and not monitor.stopped
    monitor.update(trajectory(2.0))
    assert monitor.stopped


def test_trajectories_must_share_the_grid() -> None:
    monitor = StagnationMonitor(1e-3, 2, 2)
    monitor.update(np.ones((11, 2)))
    with pytest.raises(ValueError, match="common grid"):
        monitor.update(np.ones((12, 2)))


def test_state_round_trip_continues_the_count() -> None:
    levels = geometric(30)
    straight = StagnationMonitor(1e-3, 5, 5)
    resumed = StagnationMonitor(1e-3, 5, 5)
    for a in levels[:15]:
        straight.update(trajectory(a))
        resumed.update(trajectory(a))
    resumed = StagnationMonitor.from_state(json.loads(json.dumps(resumed.state_dict())))
    assert resumed.below == straight.below > 0
    for a in levels[15:]:
        assert resumed.update(trajectory(a)) == straight.update(trajectory(a))
        assert resumed.stopped == straight.stopped


def test_fresh_state_is_strict_json() -> None:
    state = StagnationMonitor(1e-3, 2, 2).state_dict()
    json.dumps(state, allow_nan=False)
    assert math.isinf(StagnationMonitor.from_state(state).last_change)


def stagnated_monitor() -> StagnationMonitor:
    monitor = StagnationMonitor(1e-3, window=1, patience=1)
    monitor.update(trajectory(1.0))
    monitor.update(trajectory(1.0))
    assert monitor.stopped
    return monitor


def test_decision_stagnation_budget_and_carry_on() -> None:
    config = StopConfig(tolerance=1e-3, window=1, patience=1, budget=50)
    decision = stop_decision(stagnated_monitor(), 30, config)
    assert decision.reason == "stagnation" and decision.stop
    assert "stagnated" in decision.message

    fresh = StagnationMonitor.from_config(config)
    assert stop_decision(fresh, 49, config) == StopDecision(
        None, "carry on: 49 of 50 exact calls used"
    )
    budget = stop_decision(fresh, 50, config)
    assert budget.reason == "budget" and "50 of 50" in budget.message


def test_budget_rule_ignores_stagnation() -> None:
    config = StopConfig(rule="budget", budget=50)
    assert not stop_decision(stagnated_monitor(), 30, config).stop
    assert stop_decision(stagnated_monitor(), 50, config).reason == "budget"


def test_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError):
        StagnationMonitor(tolerance=0.0, window=5, patience=5)
