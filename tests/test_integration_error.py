"""The trajectory's own integration error term of the error estimate: the defect-based
estimate predicts the production run's true discretisation error (better than the
surrogate flown again at the reference tolerances, which it replaces), and it enters the
covariance as the closed-form rank-one term."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from altraj.orchestrator.config import parse_config
from altraj.orchestrator.core.aero import FunctionProvider
from altraj.orchestrator.core.error_estimate import Linearisation, estimate_error, linearise
from altraj.orchestrator.core.integration_error import (
    rank_one_covariance,
    with_tolerance,
)
from altraj.orchestrator.core.metrics import flight_values
from altraj.orchestrator.core.trajectory import integrate_trajectory
from altraj.worker.models.representative import evaluate_point

SCALE = np.array([0.02, 0.1, 0.01, 10.0])


def exact(z: np.ndarray) -> np.ndarray:
    return np.array([evaluate_point(row) for row in np.atleast_2d(z)])


@pytest.fixture(scope="module")
def case():
    """The example ascent on the exact model (so no GP error at all): its production
    run, linearisation, and the true integration error at the nodes against a run 1000
    times tighter."""
    config = parse_config({})
    provider = FunctionProvider(exact)
    production = integrate_trajectory(config, provider)
    lin = linearise(config, provider, production, SCALE)
    truth = flight_values(
        integrate_trajectory(with_tolerance(config, 1e-3), provider).states_at(lin.t)
    )
    return config, provider, production, lin, truth - lin.values


def _rms(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(a**2, axis=0))


def test_defect_estimate_predicts_the_production_runs_true_integration_error(case):
    """b from the defect (two trimmed right-hand sides per node interval) reproduces the
    production run's error against the 1000x tighter run: measured 0.1 % RMS (h and
    Mach; the surrogate flown at the reference tolerances, 100x tighter, gave 1.4 %)."""
    _, _, _, lin, true_error = case
    b = lin.integration_error
    size = _rms(true_error)
    assert np.all(size > 1e-7 * np.abs(lin.values).max(axis=0))  # a real error to predict
    assert np.all(_rms(b - true_error) < 0.01 * size)


def test_defect_estimate_agrees_with_the_tight_rerun_it_replaces(case):
    """Against the rerun at the reference tolerances (the former b): the two differ by
    the rerun's own error, ~1 % of b (tolerance proportionality, 100x tighter)."""
    config, provider, _, lin, _ = case
    tight = with_tolerance(config, config.integrator.reference_tolerance_factor)
    rerun = flight_values(integrate_trajectory(tight, provider).states_at(lin.t)) - lin.values
    assert np.all(_rms(lin.integration_error - rerun) < 0.05 * _rms(rerun))


def test_hermite_fallback_without_dense_output(case):
    """A trajectory that kept no dense output is linearised on the cubic Hermite
    interpolant of its steps: it passes through the steps with their derivatives, and
    its defect-based b still measures the Hermite solution's error (larger than the
    dense output's: O(h^4) between the steps) to the same order as the truth's."""
    config, provider, production, lin, _ = case
    bare = dataclasses.replace(production, dense=None)
    hermite = linearise(config, provider, bare, SCALE)
    assert np.allclose(hermite.values[[0, -1]], lin.values[[0, -1]], rtol=1e-12)
    truth = flight_values(
        integrate_trajectory(with_tolerance(config, 1e-3), provider).states_at(lin.t)
    )
    true_error = truth - hermite.values
    assert np.all(_rms(hermite.integration_error - true_error) < 0.1 * _rms(true_error))


def test_dense_solution_derivative_matches_central_differences(case):
    """du/dt of the dense output against central differences of the dense output."""
    _, _, production, _, _ = case
    solution = production.dense
    t = 0.5 * (solution.t[:-1] + solution.t[1:])
    step = 1e-4
    fd = (solution(t + step) - solution(t - step)) / (2 * step)
    scale = np.abs(fd).max(axis=0)
    assert np.allclose(solution.derivative(t), fd, atol=1e-6 * scale)


def test_rank_one_term_adds_b_squared_to_the_variance():
    """sd^2 = (R C R^T)_ii + b_i^2 and the covariance gains exactly b b^T."""
    rng = np.random.default_rng(3)
    n = 7
    rows = rng.normal(size=(2, n, n, 4))
    root = rng.normal(size=(4, n, n))
    C = root @ np.swapaxes(root, 1, 2)
    lin = Linearisation(
        t=np.arange(n, dtype=float),
        states=np.zeros((n, 5)),
        z=np.zeros((n, 6)),
        sensitivity=np.zeros((n, 5, n, 4)),
        rows=rows,
        values=np.ones((n, 2)),
    )
    b = rng.normal(size=(n, 2))
    plain, with_b = estimate_error(lin, C), estimate_error(lin, C, b)
    assert np.allclose(with_b.covariance - plain.covariance, rank_one_covariance(b))
    assert np.allclose(with_b.sd**2, plain.sd**2 + b**2)
    for q in range(2):
        assert np.allclose(rank_one_covariance(b)[q], np.outer(b[:, q], b[:, q]))
