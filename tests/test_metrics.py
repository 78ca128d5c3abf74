"""Trajectory error against the reference and change between trajectories, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.core.metrics import (
    accuracy_grid,
    calls_to_accuracy,
    headline_error_pct,
    mean_relative_error_pct,
    mean_scaled_difference,
    resample_held,
    trajectory_change,
)

T_REF = np.array([0.0, 1.0, 2.0, 3.0])


def test_relative_error_by_hand() -> None:
    reference = np.column_stack([[100.0, 200.0, 400.0, 400.0], [5.0, 5.0, 5.0, 5.0]])
    values = np.column_stack([[110.0, 245.0, 380.0, 380.0], [5.0, 5.5, 6.0, 6.0]])
    # altitude: 0.1, 0.225, 0.05, 0.05 -> mean 0.10625; Mach: 0, 0.1, 0.2, 0.2 -> 0.125
    np.testing.assert_allclose(mean_relative_error_pct(reference, values), [10.625, 12.5])
    np.testing.assert_allclose(mean_relative_error_pct(reference, reference), [0.0, 0.0])


def test_sign_of_the_reference_does_not_matter() -> None:
    err = mean_relative_error_pct(-np.full(4, 10.0), -np.full(4, 11.0))
    np.testing.assert_allclose(err, [10.0])


def test_a_vanishing_reference_is_rejected() -> None:
    with pytest.raises(ValueError, match="vanishes"):
        mean_relative_error_pct(np.array([1.0, 0.0, 1.0, 1.0]), np.ones(4))


def test_accuracy_grid_ends_on_the_end_time() -> None:
    np.testing.assert_allclose(accuracy_grid(2.2, 0.5), [0, 0.5, 1.0, 1.5, 2.0, 2.2])
    np.testing.assert_allclose(accuracy_grid(1.0, 0.5), [0, 0.5, 1.0])
    with pytest.raises(ValueError, match="positive"):
        accuracy_grid(1.0, 0.0)


def test_headline_is_the_worse_variable() -> None:
    assert headline_error_pct(0.02, 0.005) == 0.02
    assert headline_error_pct(0.001, 0.3) == 0.3


def test_calls_to_accuracy_means_get_and_stay_below() -> None:
    calls = [20, 24, 28, 32, 36]
    errors = [1.0, 0.05, 0.2, 0.008, 0.009]
    # 0.1 and 0.01: below from 32 on (the dip at 24 was lost again at 28); 0.001 never
    assert calls_to_accuracy(calls, errors) == {"0.1": 32, "0.01": 32, "0.001": None}
    lost = calls_to_accuracy(calls, [1.0, 0.05, 0.05, 0.05, 0.5])
    assert lost == {"0.1": None, "0.01": None, "0.001": None}
    assert calls_to_accuracy([20], [1e-4]) == {"0.1": 20, "0.01": 20, "0.001": 20}
    assert calls_to_accuracy([20, 30], [1e-4, float("nan")])["0.1"] is None
    with pytest.raises(ValueError, match="2 call counts but 1"):
        calls_to_accuracy([1, 2], [0.1])


def test_resample_held_holds_both_ends_and_checks_lengths() -> None:
    got = resample_held(np.array([-1.0, 0.5, 5.0]), np.array([0.0, 1.0]), np.array([2.0, 4.0]))
    np.testing.assert_allclose(got, [[2.0], [3.0], [4.0]])
    with pytest.raises(ValueError, match="3 times but 2 rows"):
        resample_held(T_REF, np.zeros(3), np.zeros(2))


def test_mean_scaled_difference_per_column() -> None:
    a = np.array([[1.0, 4.0], [3.0, 8.0]])
    b = np.array([[0.0, 4.0], [1.0, 0.0]])
    np.testing.assert_allclose(mean_scaled_difference(a, b, np.array([1.0, 2.0])), [1.5, 2.0])


def test_trajectory_change_by_hand() -> None:
    current = np.array([[2.0, 10.0], [4.0, 30.0]])  # column scales 3 and 20
    previous = np.array([[1.0, 10.0], [4.0, 20.0]])
    # column 0: (1/3 + 0) / 2 = 1/6; column 1: (0 + 10/20) / 2 = 1/4
    assert trajectory_change(current, previous) == pytest.approx((1 / 6 + 1 / 4) / 2)
    assert trajectory_change(current, current) == 0.0


def test_trajectory_change_of_an_identically_zero_column_is_absolute() -> None:
    current = np.zeros((2, 1))
    assert trajectory_change(current, np.array([[1.0], [-1.0]])) == pytest.approx(1.0)
