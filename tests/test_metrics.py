"""Trajectory error against the reference and change between trajectories, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.core.metrics import (
    mean_relative_error_pct,
    mean_scaled_difference,
    resample_held,
    trajectory_change,
)

T_REF = np.array([0.0, 1.0, 2.0, 3.0])


def test_relative_error_by_hand_with_interpolation_and_hold() -> None:
    reference = np.column_stack([[100.0, 200.0, 400.0, 400.0], [5.0, 5.0, 5.0, 5.0]])
    t = np.array([0.0, 2.0])
    values = np.column_stack([[110.0, 380.0], [5.0, 6.0]])
    # altitude: surrogate on the grid 110, 245 (interpolated), 380, 380 (held)
    #   -> 0.1, 0.225, 0.05, 0.05 -> mean 0.10625
    # Mach: 5, 5.5, 6, 6 -> 0, 0.1, 0.2, 0.2 -> mean 0.125
    np.testing.assert_allclose(mean_relative_error_pct(T_REF, reference, t, values), [10.625, 12.5])


def test_a_trajectory_that_ended_early_counts_as_wrong() -> None:
    reference = np.array([100.0, 200.0, 300.0, 400.0])
    exact_but_short = mean_relative_error_pct(T_REF, reference, T_REF[:2], reference[:2])
    # held at 200 for t = 2, 3: errors 0, 0, 1/3, 1/2
    np.testing.assert_allclose(exact_but_short, [100.0 * (1 / 3 + 1 / 2) / 4])
    np.testing.assert_allclose(mean_relative_error_pct(T_REF, reference, T_REF, reference), [0.0])


def test_sign_of_the_reference_does_not_matter() -> None:
    err = mean_relative_error_pct(T_REF, -np.full(4, 10.0), T_REF, -np.full(4, 11.0))
    np.testing.assert_allclose(err, [10.0])


def test_a_vanishing_reference_is_rejected() -> None:
    with pytest.raises(ValueError, match="vanishes"):
        mean_relative_error_pct(T_REF, np.array([1.0, 0.0, 1.0, 1.0]), T_REF, np.ones(4))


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
