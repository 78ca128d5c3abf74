"""The progress table, the summary sentences and the stop forecast (commands/output.py,
core/forecast.py)."""

from __future__ import annotations

import math

import pytest

from altraj.orchestrator.commands.output import (
    WIDTH,
    bar,
    progress_header,
    progress_row,
    sig,
    stop_sentence,
)
from altraj.orchestrator.core.forecast import predicted_stop_calls


def _event(**over):
    event = {
        "event": "iteration",
        "iteration": 12,
        "calls": 46,
        "budget": 250,
        "max_std": [2.0e-5, 1.1e-5, 3.3e-6, 0.037],
        "change": 2.5e-5,
        "t_end_s": 120.0,
        "trajectory_status": "final_time",
        "alt_mean_pct": 4.5e-4,
        "mach_mean_pct": 5.3e-4,
        "stop_rule": "stagnation",
        "below": 3,
        "patience": 5,
        "predicted_stop": 52,
    }
    return {**event, **over}


@pytest.mark.parametrize(
    ("value", "text"),
    [(4.5e-4, "4.5e-04"), (0.0121, "0.012"), (3.05, "3.0"), (36.0, "36"), (1.3e5, "1.3e+05")],
)
def test_sig_keeps_two_significant_digits(value, text):
    assert sig(value) == text


def test_sig_of_unknown_is_a_dash():
    assert sig(None) == sig(math.inf) == sig(math.nan) == "-"


def test_rows_fit_100_columns_and_line_up_with_the_header():
    header = progress_header()
    rows = [
        progress_row(_event()),
        progress_row(_event(iteration=9999, calls=99999, budget=99999, change=None)),
        progress_row(_event(max_std=[1.23e-300, -5e300, 1e9, 7e7], alt_mean_pct=123456.0)),
        progress_row(_event(trajectory_status="left_domain:altitude", t_end_s=87.2)),
    ]
    assert len(header) <= WIDTH and all(len(r) <= WIDTH for r in rows)
    # the right edge of every column label is the right edge of its numbers
    row = rows[0]
    for label, value in (("std CD", "2.0e-05"), ("change", "2.5e-05"), ("M %", "5.3e-04")):
        assert header.index(label) + len(label) == row.index(value) + len(value)


def test_bar_fills_against_the_budget_and_marks_the_predicted_stop():
    assert bar(125, 250, None, width=10) == "[#####.....]"
    assert bar(125, 250, 200, width=10) == "[#####...|.]"
    assert bar(250, 250, 250, width=10) == "[##########]"


def test_stop_reasons_read_as_sentences():
    assert stop_sentence("stopped", "stopped on request").startswith("Stopped on request")
    assert "stopped by" not in stop_sentence("stopped", "stopped on request")
    assert stop_sentence("budget", "evaluation budget reached: 30 of 30 exact calls") == (
        "Evaluation budget reached: 30 of 30 exact calls."
    )
    assert stop_sentence("", "").startswith("Not stopped")


def test_forecast_of_a_geometric_decay_reaches_the_tolerance_where_it_should():
    # change = 10^(-calls / 10): reaches 1e-4 at 40 calls; then 5 iterations of 2 calls
    calls = list(range(10, 32, 2))
    changes = [10 ** (-n / 10) for n in calls]
    assert predicted_stop_calls(calls, changes, 1e-4, 0, 5, 250) == 50
    assert predicted_stop_calls(calls, changes, 1e-4, 0, 5, 45) == 45  # capped at the budget


def test_forecast_is_none_without_a_decreasing_trend():
    assert predicted_stop_calls([20, 22], [None, 1e-2], 1e-4, 0, 5, 250) is None
    assert predicted_stop_calls([20, 22, 24, 26], [1e-2, 2e-2, 3e-2, 4e-2], 1e-4, 0, 5, 250) is None
    # already below tolerance twice: three more iterations at 2 calls each
    assert predicted_stop_calls([20, 22, 24], [None, 5e-5, 4e-5], 1e-4, 2, 5, 250) == 30
