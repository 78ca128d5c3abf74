"""The built-in representative adapter, through the registry."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from altraj.worker.adapters.base import Adapter, AdapterFailure, FailureClass
from altraj.worker.adapters.registry import load_adapter
from altraj.worker.models.representative import evaluate_point

Z = np.array([26e3, 6.5, 3.0, 2.0, 0.025, 300.0])


def test_registry_builds_it_and_it_evaluates() -> None:
    adapter = load_adapter("representative")
    assert isinstance(adapter, Adapter)
    assert adapter.name == "representative"
    np.testing.assert_array_equal(adapter.evaluate(Z, job_id="j1", attempt=1), evaluate_point(Z))
    adapter.close()


@pytest.mark.parametrize("bad", [[26e3, 11.0, 3.0, 2.0, 0.025, 300.0], [math.nan] * 6, [1.0]])
def test_bad_points_are_permanent_failures(bad: list[float]) -> None:
    adapter = load_adapter("representative")
    with pytest.raises(AdapterFailure) as info:
        adapter.evaluate(np.array(bad), job_id="j2", attempt=1)
    assert info.value.failure_class is FailureClass.PERMANENT
    assert "j2" in info.value.message


def test_out_of_domain_message_names_the_variable() -> None:
    adapter = load_adapter("representative")
    with pytest.raises(AdapterFailure, match="mach = 11"):
        adapter.evaluate(np.array([26e3, 11.0, 3.0, 2.0, 0.025, 300.0]), job_id="j", attempt=1)


def test_cost_option_sleeps() -> None:
    adapter = load_adapter("representative", {"cost_s": 0.05})
    start = time.perf_counter()
    adapter.evaluate(Z, job_id="j3", attempt=1)
    assert time.perf_counter() - start >= 0.05


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"cost": 1.0}, "representative.*cost: Extra inputs are not permitted"),
        ({"cost_s": "slow"}, "cost_s"),
        ({"cost_s": -1.0}, "cost_s"),
    ],
)
def test_bad_options_raise_clear_value_errors(options: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        load_adapter("representative", options)
