"""The kept inverse K^-1 of the gradient check (GPBank.keep_inverses), its O(n^2 k) growth
with the factor, and the O(n^2) gradient it feeds (gp._gradient_at_factor)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from altraj.common.domain import N_Y, N_Z
from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core import gp
from altraj.orchestrator.core.gp import (
    IDX_LOG_NOISE,
    IDX_LOG_SIGNAL,
    N_THETA,
    GPBank,
    log_marginal_likelihood,
    squared_differences,
)
from altraj.orchestrator.core.kernels import KERNELS
from altraj.orchestrator.core.updating import UPDATE_POLICIES

DOMAIN = DomainConfig().to_domain()


def along_a_path(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A DoE like a study's: unit-cube points near a smooth path (2 % scatter), so that
    with long length scales and the noise on its 1e-10 floor K is nearly singular."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(size=(n, 1))
    u = np.clip(0.2 + 0.6 * np.hstack([t, t**2, np.sin(3 * t), t, 1 - t, t**3]), 0, 1)
    u = np.clip(u + rng.normal(0.0, 0.02, u.shape), 0.0, 1.0)
    y = np.column_stack([np.sin(4 * u[:, 0]) + u[:, 1], u[:, 2] ** 2, np.cos(u[:, 3]), u[:, 4]])
    return DOMAIN.from_unit(u), y


def stiff_theta() -> np.ndarray:
    """Length scales 2-8 (unit cube), s2 = 1, noise variance on the 1e-10 floor."""
    theta = np.empty((N_Y, N_THETA))
    theta[:, :N_Z] = np.log(np.linspace(2.0, 8.0, N_Z))
    theta[:, IDX_LOG_SIGNAL] = 0.0
    theta[:, IDX_LOG_NOISE] = np.log(1e-10)
    return theta


def lower(a: np.ndarray) -> np.ndarray:
    return np.tril(a)


def test_the_grown_inverse_is_a_fresh_dpotri_of_the_grown_factor_to_rounding() -> None:
    """Three growths (by 3, 1 and 5 points) of a nearly singular K (condition number
    above 1e11): the kept inverse's lower triangle within 1e-9 of the largest entry of
    a fresh dpotri of the same grown factor (measured ~1e-14 on the bench DoE at n =
    2000). Without the rank-k term of the old block the error is of order 1."""
    z, y = along_a_path(160, seed=0)
    bank = GPBank(DOMAIN, seed=0)
    bank.condition(z[:151], y[:151], stiff_theta())
    bank.keep_inverses()
    for n in (154, 155, 160):
        bank.update(z[:n], y[:n])
    assert bank.state_dict()["factor_sizes"] == [151, 154, 155, 160]
    for j in range(N_Y):
        factor = bank._state().factors[j]
        chol = factor.chol
        assert np.linalg.cond(chol @ chol.T) > 1e11
        fresh = lower(gp._inverse_lower(chol))
        kept = lower(factor.inverse)
        assert np.abs(kept - fresh).max() <= 1e-9 * np.abs(fresh).max()


@pytest.mark.parametrize("kernel", ["matern52", "rbf"])
def test_the_gradient_from_the_kept_inverse_is_the_likelihood_gradient(kernel: str) -> None:
    """Well conditioned (noise 1e-3): the projected gradient of a grown bank with kept
    inverses equals that of :func:`log_marginal_likelihood` (the fit's own path: full
    squared differences, a fresh factorisation and dpotri, the signal term summed over
    n^2 products) to 1e-8, component by component."""
    z, y = along_a_path(70, seed=1)
    theta = stiff_theta()
    theta[:, IDX_LOG_NOISE] = np.log(1e-3)
    bank = GPBank(DOMAIN, SurrogateConfig(kernel=kernel), seed=0)
    bank.keep_inverses()
    bank.condition(z[:60], y[:60], theta)
    bank.update(z, y)
    grad = bank.projected_gradient()
    sq_diff = squared_differences(DOMAIN.to_unit(z))
    y_standard = (y - y.mean(axis=0)) / y.std(axis=0)
    for j in range(N_Y):
        _, expected = log_marginal_likelihood(theta[j], sq_diff, y_standard[:, j], KERNELS[kernel])
        np.testing.assert_allclose(grad[j], expected, rtol=1e-8, atol=1e-8 * np.abs(expected).max())


def test_the_gradient_with_and_without_kept_inverses_agrees_to_rounding_when_stiff() -> None:
    """Nearly singular K: the gradient from the grown inverse and from a fresh dpotri of
    the same factor differ by rounding only (1e-6 of the largest component), the
    signal term, exact from y.alpha, alpha.alpha and tr K^-1, is the same in both, and
    both are :func:`log_marginal_likelihood`'s gradient to rounding."""
    z, y = along_a_path(200, seed=2)
    kept, fresh = GPBank(DOMAIN, seed=0), GPBank(DOMAIN, seed=0)
    kept.keep_inverses()
    for bank in (kept, fresh):
        bank.condition(z[:190], y[:190], stiff_theta())
        bank.update(z[:195], y[:195])
        bank.update(z, y)
    assert not any(f.inverse is not None for f in fresh._state().factors)
    a, b = kept.projected_gradient(), fresh.projected_gradient()
    sq_diff = squared_differences(DOMAIN.to_unit(z))
    y_standard = (y - y.mean(axis=0)) / y.std(axis=0)
    for j in range(N_Y):
        assert np.abs(a[j] - b[j]).max() <= 1e-6 * np.abs(b[j]).max()
        np.testing.assert_allclose(a[j, IDX_LOG_SIGNAL], b[j, IDX_LOG_SIGNAL], rtol=1e-9)
        # the fit's own path (the old check's sums): the same to rounding, 1e-5 of the
        # largest component (noise components on their floor are projected away)
        _, summed = log_marginal_likelihood(
            stiff_theta()[j], sq_diff, y_standard[:, j], KERNELS["matern52"]
        )
        free = a[j] != 0.0
        assert np.abs(a[j] - summed)[free].max() <= 1e-5 * np.abs(summed).max()


def test_the_signal_term_equals_the_sum_of_its_n_squared_products() -> None:
    """sum_ab (alpha alpha^T - K^-1)_ab s2 F_ab = y.alpha - s alpha.alpha - n + s tr K^-1
    (K = s2 F + s I): the identity the gradient check uses, against the direct sum on a
    well-conditioned K (noise 1e-2)."""
    z, y = along_a_path(50, seed=3)
    theta = stiff_theta()[0]
    theta[IDX_LOG_NOISE] = np.log(1e-2)
    x = DOMAIN.to_unit(z)
    y0 = (y[:, 0] - y[:, 0].mean()) / y[:, 0].std()
    scale = np.sqrt(5.0) * np.exp(-theta[:N_Z])
    K_f = gp._gram(x, x, scale, 1.0, KERNELS["matern52"])
    K = K_f + 1e-2 * np.eye(50)
    inverse = np.linalg.inv(K)
    alpha = inverse @ y0
    direct = 0.5 * float(np.sum((np.outer(alpha, alpha) - inverse) * K_f))
    factor = gp._factor(K_f.copy(), 1e-2, y0)
    grad = gp._gradient_at_factor(theta, x, y0, factor, KERNELS["matern52"])
    np.testing.assert_allclose(grad[IDX_LOG_SIGNAL], direct, rtol=1e-9)


def test_the_gradient_policy_keeps_inverses_and_a_resumed_bank_rebuilds_them_bit_for_bit() -> None:
    z, y = along_a_path(80, seed=4)
    config = SurrogateConfig(update_policy="gradient", gradient_tolerance=1e9)
    bank, check = GPBank(DOMAIN, config, seed=0), UPDATE_POLICIES.get("gradient")(config)
    check.update(bank, z[:60], y[:60])
    assert bank.keeps_inverses and check.reoptimised
    check.update(bank, z[:64], y[:64])
    check.update(bank, z[:68], y[:68])
    assert not check.reoptimised
    state = json.loads(json.dumps(bank.state_dict()))
    resumed = GPBank(DOMAIN, config, seed=0)
    resumed.load_state(state, z[:68], y[:68])
    assert resumed.keeps_inverses
    for a, b in zip(bank._state().factors, resumed._state().factors, strict=True):
        # K^-1 (the lower triangle; above it the checks' stored kernel weights)
        np.testing.assert_array_equal(np.tril(a.inverse), np.tril(b.inverse))
    np.testing.assert_array_equal(bank.projected_gradient(), resumed.projected_gradient())


def test_the_kernel_weight_alone_is_the_weight_of_profile_and_weight_to_the_bit() -> None:
    s = np.random.default_rng(5).uniform(0.0, 40.0, 1000)
    for kernel in KERNELS.values():
        np.testing.assert_array_equal(kernel.weight(s), kernel.profile_and_weight(s)[1])


def test_squared_differences_are_the_per_dimension_squared_differences() -> None:
    x = np.random.default_rng(6).uniform(size=(9, N_Z))
    expected = ((x[:, None, :] - x[None, :, :]) ** 2).reshape(-1, N_Z).T
    np.testing.assert_array_equal(squared_differences(x), expected)
