"""Calibrated predictive: on functions drawn from a GP with known hyperparameters, the
Laplace mixture's nominal 90 % interval holds ~90 % of test values where the plug-in
(maximum-likelihood) one holds far fewer; and the fit warnings name bound hits."""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from altraj.common.domain import Domain
from altraj.orchestrator.config import SurrogateConfig
from altraj.orchestrator.core.calibration import (
    fit_warnings,
    hyperparameter_mixture,
    mixture_covariance,
)
from altraj.orchestrator.core.gp import GPBank
from altraj.orchestrator.core.kernels import MATERN52

UNIT = Domain((0.0,) * 6, (1.0,) * 6)
LENGTH_SCALES = np.array([0.4, 0.6, 0.8, 1.0, 1.5, 2.0])
Z90 = 1.6448536269514722  # scipy.stats.norm.ppf(0.95)


def gp_draw(rng, n, m):
    """Training (n) and test (m) values of 4 independent Matérn-5/2 draws, unit variance."""
    x = rng.uniform(size=(n + m, 6))
    s = MATERN52.distance_factor * cdist(x / LENGTH_SCALES, x / LENGTH_SCALES, "sqeuclidean")
    L = np.linalg.cholesky(MATERN52.profile(s) + 1e-8 * np.eye(n + m))
    y = L @ rng.standard_normal((n + m, 4))
    return x[:n], y[:n], x[n:], y[n:]


def coverage(n: int, reps: int, seed: int) -> tuple[float, float]:
    """(plug-in, Laplace-mixture) fraction of test values in the nominal 90 % interval."""
    rng = np.random.default_rng(seed)
    plug, mix = [], []
    for rep in range(reps):
        X, Y, Xt, Yt = gp_draw(rng, n, 100)
        bank = GPBank(UNIT, SurrogateConfig(restarts=2), seed=rep)
        bank.fit(X, Y, warm_start=False)
        mu = bank.predict_mean(Xt)
        plug.append(np.abs(Yt - mu) < Z90 * np.sqrt(bank.predict_variance(Xt)))
        mixture = hyperparameter_mixture(bank, X, Y, 32, rng)
        var = np.stack([np.diag(c) for c in mixture_covariance(bank, mixture, Xt)], axis=1)
        mix.append(np.abs(Yt - mu) < Z90 * np.sqrt(var))
    return float(np.mean(plug)), float(np.mean(mix))


def test_laplace_mixture_meets_its_nominal_coverage_where_plug_in_does_not():
    plug, mix = coverage(n=30, reps=6, seed=3)
    assert 0.84 <= mix <= 0.96, mix
    assert plug < mix - 0.04, (plug, mix)


def test_fit_warnings_name_a_length_scale_at_its_bound():
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(15, 6))
    Y = np.column_stack([np.sin(3 * X[:, 0]), X[:, 1], np.cos(X[:, 0]), X[:, 0] + X[:, 2]])
    bank = GPBank(UNIT, SurrogateConfig(restarts=1), seed=0)
    bank.fit(X, Y, warm_start=False)
    lines = fit_warnings(bank, bank.projected_gradient())
    assert any(
        "CD GP" in line and "length scale of" in line and "upper bound 100" in line
        for line in lines
    ), lines


def test_mixture_draws_are_truncated_to_the_bounds_not_piled_on_them():
    """A length scale at its upper bound: clipping would put about half the draws exactly
    on the bound (weighted as if they were where they were drawn); the truncated
    proposal draws them inside."""
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(15, 6))
    Y = np.column_stack([np.sin(3 * X[:, 0]), X[:, 1], np.cos(X[:, 0]), X[:, 0] + X[:, 2]])
    bank = GPBank(UNIT, SurrogateConfig(restarts=1), seed=0)
    bank.fit(X, Y, warm_start=False)
    lo, hi = bank.bounds[:6, 0], bank.bounds[:6, 1]
    assert np.any(bank.theta[:, :6] >= hi - 1e-6)  # the case: some length scale at its bound
    mixture = hyperparameter_mixture(bank, X, Y, 32, rng)
    thetas = mixture.thetas[:, :, :6]
    assert np.all((thetas >= lo) & (thetas <= hi))
    on_bound = np.isclose(thetas, hi, rtol=0.0, atol=1e-9) | np.isclose(thetas, lo, atol=1e-9)
    at_fit = np.isclose(thetas, bank.theta[None, :, :6], rtol=0.0, atol=1e-12)
    assert not np.any(on_bound & ~at_fit)
