"""Pathwise posterior samples: the spectral densities, the feature count, and the
samples' mean and covariance against the GP posterior (computed here from scratch)."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.common.domain import IDX_CM, N_Y, N_Z
from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core.aero import AeroProvider
from altraj.orchestrator.core.gp import IDX_LOG_NOISE, IDX_LOG_SIGNAL, N_THETA, GPBank
from altraj.orchestrator.core.kernels import KERNELS
from altraj.orchestrator.core.samples import (
    DEFAULT_FEATURES,
    FourierPrior,
    draw_posterior_samples,
    spectral_frequencies,
)

DOMAIN = DomainConfig().to_domain()


def outputs(u: np.ndarray) -> np.ndarray:
    """A smooth 6-D -> 4 function on the unit cube, outputs of different scales."""
    return np.column_stack(
        [
            np.sin(3 * u[:, 0]) + u[:, 1] ** 2,
            np.cos(2 * u[:, 2] * u[:, 3]) + u[:, 0],
            0.01 * (u[:, 4] - u[:, 5] ** 3 + 0.1 * u[:, 0]),
            40.0 + 10.0 * np.exp(u[:, 1]),
        ]
    )


def conditioned_bank(
    kernel: str = "matern52", n: int = 25
) -> tuple[GPBank, np.ndarray, np.ndarray]:
    """A bank conditioned (fixed, well-conditioned hyperparameters) on n random points."""
    rng = np.random.default_rng(7)
    u = rng.uniform(size=(n, N_Z))
    z, y = DOMAIN.from_unit(u), outputs(u)
    theta = np.empty((N_Y, N_THETA))
    theta[:, :N_Z] = np.log(rng.uniform(0.4, 1.2, (N_Y, N_Z)))
    theta[:, IDX_LOG_SIGNAL] = 0.0
    theta[:, IDX_LOG_NOISE] = np.log(1e-4)
    bank = GPBank(DOMAIN, SurrogateConfig(kernel=kernel))
    bank.condition(z, y, theta)
    return bank, z, y


def exact_posterior(
    bank: GPBank, z: np.ndarray, y: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean (m, 4) and covariance (4, m, m) at q, original units, written out
    from R&W eqs. 2.23-2.24 with the bank's hyperparameters (independent of gp.py)."""
    x, xq = DOMAIN.to_unit(z), DOMAIN.to_unit(q)
    y_mean, y_std = y.mean(axis=0), y.std(axis=0)
    means, covs = [], []
    for j, theta in enumerate(bank.theta):
        inv_l = np.exp(-theta[:N_Z])

        def k(a, b, theta=theta, inv_l=inv_l):
            r2 = (((a[:, None, :] - b[None, :, :]) * inv_l) ** 2).sum(-1)
            return np.exp(theta[IDX_LOG_SIGNAL]) * bank.kernel.profile(
                bank.kernel.distance_factor * r2
            )

        K = k(x, x) + np.exp(theta[IDX_LOG_NOISE]) * np.eye(len(x))
        Kq = k(xq, x)
        means.append(
            y_mean[j] + y_std[j] * Kq @ np.linalg.solve(K, (y[:, j] - y_mean[j]) / y_std[j])
        )
        covs.append(y_std[j] ** 2 * (k(xq, xq) - Kq @ np.linalg.solve(K, Kq.T)))
    return np.column_stack(means), np.array(covs)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_spectral_frequencies_reproduce_the_kernel(kernel):
    """Bochner: E[cos(omega . tau)] = f(c |tau|^2) at unit length scales."""
    spec = KERNELS[kernel]
    omega = spectral_frequencies(spec, 200_000, np.random.default_rng(0))
    tau = np.random.default_rng(1).normal(size=(8, N_Z)) * np.linspace(0.05, 0.8, 8)[:, None]
    estimate = np.cos(omega @ tau.T).mean(axis=0)
    exact = spec.profile(spec.distance_factor * (tau**2).sum(axis=1))
    np.testing.assert_allclose(estimate, exact, atol=0.01)  # 6 standard errors


def test_feature_kernel_error_follows_the_feature_count():
    """One sample's feature kernel k_F errs by <= sqrt(1.5 / F) s2 (rms, R&R 2007), and
    quadrupling F halves it: the justification of DEFAULT_FEATURES."""
    bank, _, _ = conditioned_bank()
    x = np.random.default_rng(3).uniform(size=(40, N_Z))
    theta = bank.theta

    def rms_error(n_features: int) -> float:
        prior = FourierPrior.draw(bank, n_features, np.random.default_rng(n_features))
        estimate = prior.kernel_estimate(x, x)
        exact = np.array(
            [
                bank.kernel.profile(
                    bank.kernel.distance_factor
                    * (((x[:, None] - x[None]) * np.exp(-t[:N_Z])) ** 2).sum(-1)
                )
                for t in theta
            ]
        )
        return float(np.sqrt(np.mean((estimate - exact) ** 2)))

    small, large = rms_error(DEFAULT_FEATURES), rms_error(4 * DEFAULT_FEATURES)
    assert small < np.sqrt(1.5 / DEFAULT_FEATURES)
    assert 1.4 < small / large < 2.8


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_samples_reproduce_the_posterior_mean_and_covariance(kernel):
    """2000 samples at 5 points: mean within 4.5 standard errors, variances within 15 %
    (4.7 standard errors) and correlations within 0.12 of the exact posterior's. The
    match is exact in expectation for any F (each sample draws its own features), so a
    small F (64) both shows it and keeps the test fast."""
    bank, z, y = conditioned_bank(kernel, n=15)
    q = np.vstack(
        [
            z[:2] + 0.01 * (DOMAIN.bounds[:, 1] - DOMAIN.bounds[:, 0]),
            DOMAIN.from_unit(np.random.default_rng(5).uniform(size=(3, N_Z))),
        ]
    )
    mean, cov = exact_posterior(bank, z, y, q)
    np.testing.assert_allclose(bank.predict_mean(q), mean, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(
        bank.predict_variance(q), np.array([np.diag(c) for c in cov]).T, rtol=1e-5, atol=1e-12
    )
    n = 2000
    draws = np.array([s.evaluate(q) for s in draw_posterior_samples(bank, n, 11, n_features=64)])
    std = np.sqrt(np.array([np.diag(c) for c in cov]).T)
    assert np.all(np.abs(draws.mean(axis=0) - mean) < 4.5 * std / np.sqrt(n))
    for j in range(N_Y):
        sample_cov = np.cov(draws[:, :, j], rowvar=False)
        np.testing.assert_allclose(np.diag(sample_cov) / np.diag(cov[j]), 1.0, atol=0.15)
        s, e = np.sqrt(np.diag(sample_cov)), np.sqrt(np.diag(cov[j]))
        np.testing.assert_allclose(sample_cov / np.outer(s, s), cov[j] / np.outer(e, e), atol=0.12)


def test_a_sample_is_a_seeded_aero_provider_with_consistent_paths():
    bank, z, _ = conditioned_bank()
    first, second = draw_posterior_samples(bank, 2, seed=(3, 1))
    assert isinstance(first, AeroProvider)
    q = DOMAIN.from_unit(np.random.default_rng(2).uniform(size=(4, N_Z)))
    batch = first.evaluate(q)
    rows = np.vstack([first.evaluate(row) for row in q])
    np.testing.assert_allclose(rows, batch, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(first.pitching_moment(q), batch[:, IDX_CM], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(first.pitching_moment(q[0])[0], batch[0, IDX_CM], rtol=1e-12)
    again = draw_posterior_samples(bank, 1, seed=(3, 1))[0]
    np.testing.assert_array_equal(again.evaluate(q), batch)
    assert not np.allclose(second.evaluate(q), batch)
    # near the data every sample stays close to the observations (noise 1e-4)
    spread = np.ptp(bank.predict_mean(z), axis=0)
    assert np.all(np.abs(first.evaluate(z[:3]) - bank.predict_mean(z[:3])) < 0.05 * spread)


def test_bad_requests_are_refused():
    bank, _, _ = conditioned_bank()
    with pytest.raises(ValueError, match="at least one sample"):
        draw_posterior_samples(bank, 0)
    unknown = KERNELS["rbf"].__class__("rq", 1.0, np.exp, lambda s: (s, s), np.exp)
    with pytest.raises(ValueError, match="no spectral density"):
        spectral_frequencies(unknown, 4, np.random.default_rng(0))
