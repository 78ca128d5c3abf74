"""The stacked factorisation of one output's GP at many hyperparameter vectors equals the
bank conditioned at each vector, and the mixture covariance built from it equals the
mixture recomputed from one conditioned bank per draw."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from altraj.common.domain import N_Y, Domain
from altraj.orchestrator.config import SurrogateConfig
from altraj.orchestrator.core.calibration import (
    NEGLIGIBLE_WEIGHT,
    hyperparameter_mixture,
    mixture_covariance,
)
from altraj.orchestrator.core.gp import GPBank, log_marginal_likelihood, squared_differences
from altraj.orchestrator.core.stacked_gp import factorise, mixture_moments

UNIT = Domain((0.0,) * 6, (1.0,) * 6)


def training_set(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = rng.uniform(size=(n, 6))
    y = np.column_stack(
        [np.sin(3 * x[:, 0]) + x[:, 1], x[:, 1] * x[:, 2], np.cos(2 * x[:, 3]), x[:, 4] + x[:, 5]]
    )
    return x, y


def fitted_bank(x: np.ndarray, y: np.ndarray) -> GPBank:
    bank = GPBank(UNIT, SurrogateConfig(restarts=1), seed=0)
    bank.fit(x, y, warm_start=False)
    return bank


def standardised(bank: GPBank, y: np.ndarray) -> np.ndarray:
    return (y - bank.output_mean) / bank.output_scale


def conditioned(bank: GPBank, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> GPBank:
    clone = copy.copy(bank)
    clone.condition(x, y, theta)
    return clone


def perturbed_thetas(bank: GPBank, rng: np.random.Generator, k: int) -> np.ndarray:
    """(k, 4, N_THETA) the fit's hyperparameters with the length scales and signal moved."""
    thetas = np.repeat(bank.theta[None], k, axis=0)
    thetas[:, :, :7] += rng.normal(scale=0.5, size=(k, N_Y, 7))
    return np.clip(thetas, bank.bounds[:, 0], bank.bounds[:, 1])


def test_stacked_likelihoods_and_moments_equal_the_bank_conditioned_at_each_vector():
    rng = np.random.default_rng(1)
    x, y = training_set(rng, 25)
    bank = fitted_bank(x, y)
    thetas = perturbed_thetas(bank, rng, 5)
    sq_diff, y_std = squared_differences(bank.training_inputs), standardised(bank, y)
    u = rng.uniform(size=(7, 6))
    for j in range(N_Y):
        stack = factorise(thetas[:, j], sq_diff, y_std[:, j], bank.kernel)
        for k, theta in enumerate(thetas):
            reference = conditioned(bank, x, y, theta)
            lml = reference.condition(x, y, theta)[j].log_marginal_likelihood
            assert stack.log_marginal_likelihood[k] == pytest.approx(lml, rel=1e-7)
            exact = log_marginal_likelihood(theta[j], sq_diff, y_std[:, j], bank.kernel)[0]
            assert stack.log_marginal_likelihood[k] == pytest.approx(exact, rel=1e-9)
            mean, cov = reference.predict_output_moments(u, j)
            weights = np.eye(len(thetas))[k]  # the one draw k, about a centre of 0
            args = (bank.training_inputs, u, bank.output_mean[j], bank.output_scale[j])
            centre = np.zeros(len(u))
            got = mixture_moments(stack, weights, *args, centre, bank.kernel)
            assert np.allclose(got, cov + np.outer(mean, mean), rtol=1e-8, atol=1e-12)


def test_a_vector_that_needs_jitter_gets_the_banks_jitter():
    """A training point three times and a noise far below its bound: K + sigma2 I is
    singular in floating point, the bank factorises it with jitter, and so does the stack.
    (With the point only twice the second copy's pivot is rounding's +-eps, so whether
    the factorisation fails was a coin flip on the fitted theta: 2 of 4 seeds either way.)"""
    rng = np.random.default_rng(2)
    x, y = training_set(rng, 12)
    x, y = np.vstack([x, x[:1], x[:1]]), np.vstack([y, y[:1], y[:1]])
    bank = fitted_bank(x, y)
    theta = bank.theta
    theta[:, 7] = np.log(1e-22)  # below eps * |K|
    thetas = np.stack([theta, bank.theta])
    stack = factorise(
        thetas[:, 0],
        squared_differences(bank.training_inputs),
        standardised(bank, y)[:, 0],
        bank.kernel,
    )
    reference = conditioned(bank, x, y, theta)
    assert stack.jitter[0] > 0.0
    assert stack.jitter[0] == pytest.approx(reference.noise_variance[0] - np.exp(theta[0, 7]))
    lml = reference.condition(x, y, theta)[0].log_marginal_likelihood
    assert stack.log_marginal_likelihood[0] == pytest.approx(lml, rel=1e-6)
    assert stack.jitter[1] == 0.0


def test_mixture_covariance_equals_the_mixture_recomputed_from_conditioned_banks():
    """sum_k w_kj [C_kj + (mu_kj - mu-hat_j)(mu_kj - mu-hat_j)^T] over the draws with weight,
    each draw's GP j from a bank conditioned at that draw: the stored factors must be
    those of the mixture's own draws on its training set."""
    rng = np.random.default_rng(3)
    x, y = training_set(rng, 30)
    bank = fitted_bank(x, y)
    mixture = hyperparameter_mixture(bank, x, y, 16, rng)
    u = rng.uniform(size=(9, 6))
    mean = bank.predict_mean(u)
    weights = np.where(mixture.weights >= NEGLIGIBLE_WEIGHT, mixture.weights, 0.0)
    weights /= weights.sum(axis=0)
    expected = np.zeros((N_Y, len(u), len(u)))
    for k, theta in enumerate(mixture.thetas):
        draw = conditioned(bank, x, y, theta)
        for j in range(N_Y):
            if weights[k, j] > 0.0:
                mu, C = draw.predict_output_moments(u, j)
                d = mu - mean[:, j]
                expected[j] += weights[k, j] * (C + np.outer(d, d))
    got = mixture_covariance(bank, mixture, u)
    scale = np.abs(expected).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(got - expected) <= 1e-7 * scale)
    weights_lml = np.array(
        [
            [s.log_marginal_likelihood for s in conditioned(bank, x, y, t).condition(x, y, t)]
            for t in mixture.thetas
        ]
    )
    assert np.allclose(
        np.column_stack([f.log_marginal_likelihood for f in mixture.factors]),
        weights_lml,
        rtol=1e-7,
    )


def test_the_mixture_keeps_its_training_set_when_the_bank_is_refitted():
    """The study refits its bank in place at the next iteration; a mixture drawn before
    must keep describing the training set it was drawn on."""
    rng = np.random.default_rng(4)
    x, y = training_set(rng, 24)
    bank = fitted_bank(x, y)
    frozen = copy.copy(bank)
    mixture = hyperparameter_mixture(bank, x, y, 8, rng)
    u = rng.uniform(size=(5, 6))
    before = mixture_covariance(frozen, mixture, u)
    x2, y2 = training_set(rng, 6)
    bank.fit(np.vstack([x, x2]), np.vstack([y, y2]))
    assert mixture.bank.n_train == 24
    assert np.array_equal(mixture_covariance(frozen, mixture, u), before)
