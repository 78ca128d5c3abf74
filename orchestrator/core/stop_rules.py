"""Stop rules: small classes chosen from ``stop.rule`` by name (:data:`STOP_RULES`).

A rule looks at the loop's :class:`LoopState` after each fit and says whether its
condition holds (a message for a human) or not (None). ``stop.rule`` names one
registered rule, or several joined by ``+`` (``"band+stagnation"``), which stop only
when all of them hold (:class:`AllOf`). The evaluation budget is not a rule: it
stops every study (:func:`decide`), and ``"budget"`` is the rule that never holds.

Registered here: ``stagnation`` (paper Sec. 3.4, :mod:`altraj.orchestrator.core.stopping`),
``budget``, ``band`` (docs/band.md) and ``error`` (the linearised error estimate,
:mod:`altraj.orchestrator.core.error_estimate`). A new rule subclasses :class:`StopRule` and
registers itself with ``@STOP_RULES.register("name")``; the loop needs no edit.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from altraj.orchestrator.config import StopConfig
from altraj.orchestrator.core.forecast import predicted_stop_calls
from altraj.orchestrator.core.registry import Registry
from altraj.orchestrator.core.stopping import StagnationMonitor, StopDecision


@dataclass(frozen=True)
class LoopState:
    """What a stop rule may look at after a fit.

    ``evaluations`` are the exact calls made (initial DoE and jobs in flight included),
    ``band_width`` the relative band width of this iteration (None without a band),
    ``error`` this iteration's linearised trajectory error estimate (None when no rule
    asked for one; :mod:`altraj.orchestrator.core.error_estimate`).
    """

    monitor: StagnationMonitor
    evaluations: int
    band_width: float | None = None
    error: Any = None


@dataclass(frozen=True)
class StopHistory:
    """A study's iterations as a rule's :meth:`StopRule.forecast` reads them, oldest
    first: the exact calls after each, its stagnation change (None or inf while
    undefined) and its trajectory attrs (``band_width``, ``error_alt_pct``,
    ``error_mach_pct`` when computed); ``below`` is the stagnation monitor's current run
    of changes below tolerance."""

    calls: Sequence[int]
    changes: Sequence[float | None]
    attrs: Sequence[Mapping[str, Any]]
    below: int
    budget: int


class StopRule(ABC):
    """One stop condition. ``needs_band`` / ``needs_error_estimate`` tell the loop what
    to compute each iteration for it; :meth:`forecast` says when it is expected to hold
    (progress lines and the monitor's ETA)."""

    name: ClassVar[str]
    needs_band: ClassVar[bool] = False
    needs_error_estimate: ClassVar[bool] = False

    def __init__(self, config: StopConfig) -> None:
        self.config = config

    @abstractmethod
    def met(self, state: LoopState) -> str | None:
        """Why the condition holds (one line), or None to carry on."""

    def forecast(self, history: StopHistory) -> int | None:
        """Exact calls at which the rule is expected to hold (at most the budget), or
        None when it cannot tell (:mod:`altraj.orchestrator.core.forecast`)."""
        return None


def _crossing(history: StopHistory, values: Sequence[float | None], tolerance: float) -> int | None:
    """When a measure decaying with the calls reaches ``tolerance`` (no patience)."""
    return predicted_stop_calls(history.calls, values, tolerance, 0, 0, history.budget)


STOP_RULES: Registry[StopRule] = Registry("stop rule")


@STOP_RULES.register("stagnation")
class Stagnation(StopRule):
    """The paper's rule (Sec. 3.4): the monitor's change below tolerance ``patience`` times."""

    def met(self, state: LoopState) -> str | None:
        monitor = state.monitor
        if not monitor.stopped:
            return None
        return (
            f"trajectory stagnated: change {monitor.last_change:.3g} below tolerance "
            f"{monitor.tolerance:.3g} for {monitor.below} iterations in a row"
        )

    def forecast(self, history: StopHistory) -> int | None:
        return predicted_stop_calls(
            history.calls,
            history.changes,
            self.config.tolerance,
            history.below,
            self.config.patience,
            history.budget,
        )


@STOP_RULES.register("budget")
class BudgetOnly(StopRule):
    """Never holds: the study runs to its budget."""

    def met(self, state: LoopState) -> str | None:
        return None


@STOP_RULES.register("band")
class NarrowBand(StopRule):
    """The band's relative width of h and Mach below ``stop.band_tolerance`` (docs/band.md)."""

    needs_band = True

    def met(self, state: LoopState) -> str | None:
        width = state.band_width
        if width is None or not width < self.config.band_tolerance:
            return None
        return (
            f"trajectory band {width:.3g} below tolerance {self.config.band_tolerance:.3g} "
            "(relative width of h and Mach)"
        )

    def forecast(self, history: StopHistory) -> int | None:
        widths = [a.get("band_width") for a in history.attrs]
        return _crossing(history, widths, self.config.band_tolerance)


@STOP_RULES.register("error")
class ErrorBelowTolerance(StopRule):
    """The estimated mean relative error of h and of Mach is below ``stop.error_tolerance``
    [%] with probability ``stop.error_confidence`` (the quantile of
    :meth:`~altraj.orchestrator.core.error_estimate.ErrorEstimate.mean_error_pct`)."""

    needs_error_estimate = True

    def met(self, state: LoopState) -> str | None:
        if state.error is None:
            return None
        tol, confidence = self.config.error_tolerance, self.config.error_confidence
        pct = state.error.mean_error_pct(confidence)
        if not all(pct < tol):
            return None
        return (
            f"estimated mean error of h {pct[0]:.3g} % and Mach {pct[1]:.3g} % below "
            f"{tol:.3g} % at {confidence:.0%} confidence"
        )

    def forecast(self, history: StopHistory) -> int | None:
        def worst(attrs: Mapping[str, Any]) -> float | None:  # both must be below
            if "error_alt_pct" not in attrs or "error_mach_pct" not in attrs:
                return None
            return max(float(attrs["error_alt_pct"]), float(attrs["error_mach_pct"]))

        return _crossing(history, [worst(a) for a in history.attrs], self.config.error_tolerance)


class AllOf(StopRule):
    """Holds when every one of ``rules`` holds; named ``"a+b"`` after its parts."""

    def __init__(self, config: StopConfig, rules: list[StopRule]) -> None:
        super().__init__(config)
        self.rules = rules
        self.name = "+".join(rule.name for rule in rules)  # type: ignore[misc]
        self.needs_band = any(rule.needs_band for rule in rules)  # type: ignore[misc]
        self.needs_error_estimate = any(  # type: ignore[misc]
            rule.needs_error_estimate for rule in rules
        )

    def met(self, state: LoopState) -> str | None:
        messages = []
        for rule in self.rules:
            message = rule.met(state)
            if message is None:
                return None
            messages.append(message)
        return " and ".join(messages)

    def forecast(self, history: StopHistory) -> int | None:
        """The latest of the parts' forecasts (all must hold); None if any part has none."""
        parts = [rule.forecast(history) for rule in self.rules]
        return None if any(p is None for p in parts) else max(parts)  # type: ignore[type-var]


def rule_names(rule: str) -> list[str]:
    """The registered names in ``rule`` (``"a+b"`` -> ["a", "b"]); ValueError for an unknown
    one, naming the known rules."""
    names = [part.strip() for part in rule.split("+")]
    for name in names:
        STOP_RULES.get(name)
    return names


def make_stop_rule(config: StopConfig) -> StopRule:
    """The rule ``config.rule`` names (one name, or names joined by ``+``)."""
    rules = [STOP_RULES.get(name)(config) for name in rule_names(config.rule)]
    return rules[0] if len(rules) == 1 else AllOf(config, rules)


def decide(rule: StopRule, state: LoopState, config: StopConfig) -> StopDecision:
    """Stop when ``rule`` holds (its name is the reason; reported first: it says the
    result converged) or when ``state.evaluations`` reach ``config.budget``."""
    message = rule.met(state)
    if message is not None:
        return StopDecision(rule.name, message)
    if state.evaluations >= config.budget:
        return StopDecision(
            "budget",
            f"evaluation budget reached: {state.evaluations} of {config.budget} exact calls",
        )
    return StopDecision(None, f"carry on: {state.evaluations} of {config.budget} exact calls used")
