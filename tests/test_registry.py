"""The loop's pluggable pieces: strategies, stop rules and update policies are chosen
by name through registries, composable (stop rules), and a user's own piece runs in the
loop without any edit to it."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.config import ConfigError, StopConfig, parse_config
from altraj.orchestrator.core.registry import Registry
from altraj.orchestrator.core.stop_rules import (
    STOP_RULES,
    AllOf,
    LoopState,
    StopRule,
    decide,
    make_stop_rule,
)
from altraj.orchestrator.core.stopping import StagnationMonitor
from altraj.orchestrator.core.strategies import STRATEGIES, InfillContext, InfillStrategy
from altraj.orchestrator.core.updating import UPDATE_POLICIES, RefitEveryIteration, UpdatePolicy
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.study import Study
from altraj.worker.models.representative import evaluate_point


def test_registry_names_refuses_duplicates_and_names_the_known_ones() -> None:
    registry: Registry[object] = Registry("widget")

    @registry.register("a")
    class A:
        pass

    assert A.name == "a" and registry.get("a") is A and "a" in registry
    with pytest.raises(ValueError, match="already registered"):
        registry.register("a")(type("B", (), {}))
    with pytest.raises(ValueError, match="unknown widget 'b'; known: a"):
        registry.get("b")
    with pytest.raises(ValueError, match="without"):
        registry.register("a+b")


def test_shipped_pieces_are_registered_and_the_config_checks_names() -> None:
    assert {"gp", "random", "none"} <= set(STRATEGIES.names())
    assert {"stagnation", "budget", "band"} <= set(STOP_RULES.names())
    assert UPDATE_POLICIES.get("refit") is RefitEveryIteration
    assert isinstance(make_stop_rule(StopConfig(rule="band+stagnation")), AllOf)
    for data, field in [
        ({"infill": {"strategy": "gpp"}}, "infill.strategy: unknown infill strategy 'gpp'"),
        ({"stop": {"rule": "band+stagnaton"}}, "stop.rule: unknown stop rule 'stagnaton'"),
        ({"surrogate": {"update_policy": "x"}}, "surrogate.update_policy: unknown update"),
    ]:
        with pytest.raises(ConfigError, match=field):
            parse_config(data)


def test_all_of_holds_only_when_every_part_holds() -> None:
    config = StopConfig(rule="band+stagnation", band_tolerance=1e-3, budget=99)
    rule = make_stop_rule(config)
    assert rule.name == "band+stagnation" and rule.needs_band
    quiet = StagnationMonitor(1e-3, window=1, patience=1)
    quiet.update(np.ones((3, 2)))
    quiet.update(np.ones((3, 2)))
    assert decide(rule, LoopState(quiet, 10, 5e-4), config).reason == "band+stagnation"
    assert not decide(rule, LoopState(quiet, 10, 5e-3), config).stop
    assert decide(rule, LoopState(quiet, 99, 5e-3), config).reason == "budget"


class _FirstCandidate(InfillStrategy):
    """A user's strategy: the earliest candidate not yet known."""

    def select(self, context: InfillContext) -> np.ndarray:
        return context.candidates[len(context.done) % len(context.candidates)][None, :]


class _AfterCalls(StopRule):
    """A user's stop rule: stop after 23 calls."""

    def met(self, state: LoopState) -> str | None:
        return "23 calls" if state.evaluations >= 23 else None


class _CountingRefit(UpdatePolicy):
    """A user's update policy: the default refit, counted."""

    updates = 0

    def update(self, bank, z, y):
        type(self).updates += 1
        return bank.fit(z, y)


def test_user_pieces_run_in_the_loop_without_editing_it() -> None:
    STRATEGIES.register("first-candidate-test")(_FirstCandidate)
    STOP_RULES.register("after-23-test")(_AfterCalls)
    UPDATE_POLICIES.register("counting-test")(_CountingRefit)
    config = parse_config(
        {
            "infill": {"strategy": "first-candidate-test", "initial_points": 20},
            "stop": {"rule": "after-23-test", "budget": 40},
            "surrogate": {"update_policy": "counting-test", "restarts": 0},
        }
    )
    summary = Study(config, LocalEvaluator(evaluate_point)).run()
    assert summary.stop_reason == "after-23-test" and summary.exact_calls == 23
    assert _CountingRefit.updates == 4  # the initial DoE, then one per added point
