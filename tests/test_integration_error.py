"""The trajectory's own integration error term of the error estimate: the tight rerun's
difference predicts the production run's true discretisation error, and it enters the
covariance as the closed-form rank-one term."""

from __future__ import annotations

import numpy as np

from altraj.orchestrator.config import parse_config
from altraj.orchestrator.core.aero import FunctionProvider
from altraj.orchestrator.core.error_estimate import Linearisation, estimate_error
from altraj.orchestrator.core.integration_error import (
    discretisation_error,
    rank_one_covariance,
    with_tolerance,
)
from altraj.orchestrator.core.metrics import flight_values
from altraj.orchestrator.core.trajectory import integrate_trajectory
from altraj.worker.models.representative import evaluate_point


def exact(z: np.ndarray) -> np.ndarray:
    return np.array([evaluate_point(row) for row in np.atleast_2d(z)])


def test_tight_rerun_predicts_the_production_runs_true_integration_error():
    """On the exact model (so no GP error at all) the production run's error against a
    run 1000 times tighter is what the estimate omitted before; b, from the rerun at the
    reference tolerances (100 times tighter), must reproduce it."""
    config = parse_config({})
    provider = FunctionProvider(exact)
    production = integrate_trajectory(config, provider)
    t = np.linspace(0.0, production.t[-1], 61)
    values = flight_values(production.states_at(t))
    truth = flight_values(integrate_trajectory(with_tolerance(config, 1e-3), provider).states_at(t))
    true_error = truth - values
    b = discretisation_error(config, provider, t, values)
    for q in range(2):
        size = np.sqrt(np.mean(true_error[:, q] ** 2))
        assert size > 1e-7 * np.abs(values[:, q]).max()  # a real error to predict
        assert np.sqrt(np.mean((b[:, q] - true_error[:, q]) ** 2)) < 0.05 * size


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
