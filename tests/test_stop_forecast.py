"""Each stop rule forecasts when it will hold from its own measure (StopRule.forecast):
stagnation from the change with its patience, the band from its relative width, the
error rule from the larger estimated error, a composite from the latest of its parts."""

from __future__ import annotations

import pytest

from altraj.orchestrator.config import StopConfig
from altraj.orchestrator.core.stop_rules import StopHistory, make_stop_rule

# every measure here decays as 10^(-calls / 10): it reaches 1e-4 at 40 calls
CALLS = list(range(10, 32, 2))


def decaying(scale: float = 1.0) -> list[float]:
    return [scale * 10 ** (-n / 10) for n in CALLS]


def history(**attrs_columns: list[float]) -> StopHistory:
    attrs = [{k: v[i] for k, v in attrs_columns.items()} for i in range(len(CALLS))]
    return StopHistory(calls=CALLS, changes=decaying(), attrs=attrs, below=0, budget=250)


def rule(name: str, **fields: float):
    return make_stop_rule(StopConfig(rule=name, **fields))


def test_stagnation_adds_its_patience_to_the_crossing() -> None:
    assert rule("stagnation", tolerance=1e-4, patience=5).forecast(history()) == 50


def test_band_forecasts_where_its_width_reaches_the_tolerance() -> None:
    h = history(band_width=decaying())
    assert rule("band", band_tolerance=1e-4).forecast(h) == 40
    assert rule("band", band_tolerance=1e-5).forecast(h) == 50


def test_error_rule_waits_for_the_larger_of_the_two_errors() -> None:
    h = history(error_alt_pct=decaying(), error_mach_pct=decaying(10.0))  # Mach 10x larger
    assert rule("error", error_tolerance=1e-4).forecast(h) == 50


def test_a_rule_without_its_measure_or_trend_has_no_forecast() -> None:
    assert rule("band", band_tolerance=1e-4).forecast(history()) is None
    rising = history(band_width=decaying()[::-1])
    assert rule("band", band_tolerance=1e-4).forecast(rising) is None
    assert rule("budget").forecast(history()) is None


def test_a_composite_holds_at_the_latest_of_its_parts() -> None:
    h = history(band_width=decaying())
    both = rule("band+stagnation", band_tolerance=1e-4, tolerance=1e-4, patience=5)
    assert both.forecast(h) == 50
    assert rule("band+budget", band_tolerance=1e-4).forecast(h) is None


@pytest.mark.slow
def test_a_band_study_publishes_a_forecast_of_its_stop() -> None:
    """Through the loop: the progress events of a band-rule study carry a prediction."""
    from short_study import short_config

    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.study import Study
    from altraj.worker.models.representative import evaluate_point

    events: list[dict] = []
    cfg = short_config(stop={"rule": "band", "band_tolerance": 1e-5, "budget": 40})
    Study(cfg, LocalEvaluator(evaluate_point), on_progress=events.append).run()
    predictions = [e.get("predicted_stop") for e in events if e.get("event") == "iteration"]
    assert any(p is not None for p in predictions), predictions
    assert all(p is None or 0 < p <= 40 for p in predictions)
