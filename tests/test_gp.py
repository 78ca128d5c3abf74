"""The GP bank against scikit-learn, against its own identities, and on bad input."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process import kernels as sk_kernels

from altraj.common.domain import IDX_CM, N_Y, N_Z, Y_NAMES
from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core.aero import AeroProvider
from altraj.orchestrator.core.gp import (
    INITIAL_LENGTH_SCALE,
    N_THETA,
    SIGNAL_VARIANCE_BOUNDS,
    GPBank,
    cholesky_with_jitter,
    log_marginal_likelihood,
    squared_differences,
)
from altraj.orchestrator.core.kernels import KERNELS

DOMAIN = DomainConfig().to_domain()
KERNEL_NAMES = sorted(KERNELS)
PROPERTY = settings(max_examples=15, deadline=None)


def outputs(u: np.ndarray) -> np.ndarray:
    """A smooth 6-D -> 4 test function on the unit cube, outputs of different scales."""
    return np.column_stack(
        [
            np.sin(3 * u[:, 0]) + u[:, 1] ** 2 + 0.3 * u[:, 2] * u[:, 3],
            np.cos(2 * u[:, 2] * u[:, 3]) + u[:, 0],
            0.01 * (u[:, 4] - u[:, 5] ** 3 + 0.1 * u[:, 0] - 0.5 * u[:, 3]),
            40.0 + 10.0 * np.exp(u[:, 1]) + u[:, 4],
        ]
    )


def training_set(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    u = np.random.default_rng(seed).uniform(size=(n, N_Z))
    return DOMAIN.from_unit(u), outputs(u)


def fixed_theta(seed: int = 0) -> np.ndarray:
    """Well-conditioned hyperparameters (4, N_THETA): l in [0.3, 1.5], s2 ~ 1, sigma2 ~ 1e-3."""
    rng = np.random.default_rng(seed)
    theta = np.empty((N_Y, N_THETA))
    theta[:, :N_Z] = np.log(rng.uniform(0.3, 1.5, (N_Y, N_Z)))
    theta[:, N_Z] = np.log(rng.uniform(0.5, 2.0, N_Y))
    theta[:, N_Z + 1] = np.log(rng.uniform(5e-4, 2e-3, N_Y))
    return theta


def conditioned_bank(n: int, kernel: str = "matern52", seed: int = 0) -> GPBank:
    bank = GPBank(DOMAIN, SurrogateConfig(kernel=kernel))
    z, y = training_set(n, seed)
    bank.condition(z, y, fixed_theta(seed))
    return bank


def sklearn_kernel(kernel: str, theta: np.ndarray):
    """scikit-learn's s2 * k(l) + sigma2 White for our theta row; its theta is (s2, l, sigma2)."""
    length = np.exp(theta[:N_Z])
    nu = {"matern52": 2.5, "matern32": 1.5}.get(kernel)
    base = sk_kernels.RBF(length) if nu is None else sk_kernels.Matern(length, nu=nu)
    signal = sk_kernels.ConstantKernel(
        np.exp(theta[N_Z]), constant_value_bounds=SIGNAL_VARIANCE_BOUNDS
    )
    return signal * base + sk_kernels.WhiteKernel(np.exp(theta[N_Z + 1]))


def sklearn_theta(theta: np.ndarray) -> np.ndarray:
    return np.r_[theta[N_Z], theta[:N_Z], theta[N_Z + 1]]


def sklearn_gp(kernel: str, theta: np.ndarray, x: np.ndarray, y: np.ndarray):
    gp = GaussianProcessRegressor(
        sklearn_kernel(kernel, theta), alpha=0.0, normalize_y=True, optimizer=None
    )
    return gp.fit(x, y)


def standardised(y: np.ndarray) -> np.ndarray:
    return (y - y.mean()) / y.std()


# --------------------------------------------------------------------------- scikit-learn


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_mean_and_variance_match_sklearn(kernel: str) -> None:
    bank = conditioned_bank(60, kernel)
    z, y = training_set(60)
    zq = DOMAIN.from_unit(np.random.default_rng(9).uniform(size=(40, N_Z)))
    mean, var = bank.predict_mean(zq), bank.predict_variance(zq)
    for j in range(N_Y):
        theta = bank.theta[j]
        gp = sklearn_gp(kernel, theta, DOMAIN.to_unit(z), y[:, j])
        sk_mean, sk_std = gp.predict(DOMAIN.to_unit(zq), return_std=True)
        # scikit-learn's variance includes the WhiteKernel noise; ours is the latent one.
        sk_var = sk_std**2 - np.exp(theta[N_Z + 1]) * y[:, j].std() ** 2
        np.testing.assert_allclose(mean[:, j], sk_mean, rtol=1e-8, err_msg=Y_NAMES[j])
        np.testing.assert_allclose(var[:, j], sk_var, rtol=1e-8, err_msg=Y_NAMES[j])


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_one_output_moments_match_sklearn_and_the_bank(kernel: str) -> None:
    """predict_output_moments: the mean and the full latent covariance of one GP, against
    scikit-learn's return_cov (its WhiteKernel noise on the diagonal taken off) and the
    bank's own four-output paths."""
    bank = conditioned_bank(40, kernel)
    z, y = training_set(40)
    zq = DOMAIN.from_unit(np.random.default_rng(5).uniform(size=(12, N_Z)))
    all_cov = bank.predict_covariance(zq)
    for j in range(N_Y):
        mean, cov = bank.predict_output_moments(zq, j)
        theta = bank.theta[j]
        gp = sklearn_gp(kernel, theta, DOMAIN.to_unit(z), y[:, j])
        sk_mean, sk_cov = gp.predict(DOMAIN.to_unit(zq), return_cov=True)
        sk_cov -= np.exp(theta[N_Z + 1]) * y[:, j].std() ** 2 * np.eye(len(zq))
        np.testing.assert_allclose(mean, sk_mean, rtol=1e-8, err_msg=Y_NAMES[j])
        scale = np.max(np.abs(sk_cov))
        np.testing.assert_allclose(cov, sk_cov, rtol=1e-6, atol=1e-8 * scale, err_msg=Y_NAMES[j])
        np.testing.assert_allclose(cov, all_cov[j], rtol=1e-12, atol=1e-14 * scale)


@PROPERTY
@given(
    kernel=st.sampled_from(KERNEL_NAMES),
    seed=st.integers(0, 10_000),
    n=st.integers(5, 40),
)
def test_lml_and_gradient_match_sklearn(kernel: str, seed: int, n: int) -> None:
    z, y = training_set(n, seed)
    x = DOMAIN.to_unit(z)
    theta = fixed_theta(seed)[seed % N_Y]
    lml, grad = log_marginal_likelihood(
        theta, squared_differences(x), standardised(y[:, 1]), KERNELS[kernel]
    )
    gp = sklearn_gp(kernel, theta, x, y[:, 1])
    sk_lml, sk_grad = gp.log_marginal_likelihood(sklearn_theta(theta), eval_gradient=True)
    assert lml == pytest.approx(sk_lml, rel=1e-8, abs=1e-8)
    np.testing.assert_allclose(sklearn_theta(grad), sk_grad, rtol=1e-7, atol=1e-7)


@PROPERTY
@given(kernel=st.sampled_from(KERNEL_NAMES), seed=st.integers(0, 10_000))
def test_gradient_matches_finite_differences(kernel: str, seed: int) -> None:
    z, y = training_set(15, seed)
    sq_diff = squared_differences(DOMAIN.to_unit(z))
    theta = fixed_theta(seed)[0]
    lml = lambda t: log_marginal_likelihood(t, sq_diff, standardised(y[:, 0]), KERNELS[kernel])  # noqa: E731
    h = 1e-6
    numeric = [(lml(theta + h * e)[0] - lml(theta - h * e)[0]) / (2 * h) for e in np.eye(N_THETA)]
    np.testing.assert_allclose(lml(theta)[1], numeric, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_fitted_lml_at_least_sklearn(kernel: str) -> None:
    z, y = training_set(40, seed=3)
    config = SurrogateConfig(kernel=kernel, restarts=3)
    summaries = GPBank(DOMAIN, config).fit(z, y)
    start = np.r_[np.full(N_Z, np.log(INITIAL_LENGTH_SCALE)), 0.0, np.log(1e-6)]
    for j, summary in enumerate(summaries):
        sk_kernel = sklearn_kernel(kernel, start)
        sk_kernel.k1.k2.length_scale_bounds = config.length_scale_bounds
        sk_kernel.k2.noise_level_bounds = config.noise_bounds
        gp = GaussianProcessRegressor(
            sk_kernel, alpha=0.0, normalize_y=True, n_restarts_optimizer=3, random_state=0
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gp.fit(DOMAIN.to_unit(z), y[:, j])
        assert summary.log_marginal_likelihood >= gp.log_marginal_likelihood_value_ - 1e-3, Y_NAMES[
            j
        ]


# --------------------------------------------------------------------------- fitting


def test_fit_respects_the_configured_bounds() -> None:
    z, y = training_set(30)
    config = SurrogateConfig(length_scale_bounds=(0.2, 5.0), noise_bounds=(1e-6, 1e-3))
    theta = GPBank(DOMAIN, config).fit(z, y)[0].theta
    assert np.all(np.exp(theta[:N_Z]) >= 0.2 * (1 - 1e-12))
    assert np.all(np.exp(theta[:N_Z]) <= 5.0 * (1 + 1e-12))
    assert 1e-6 * (1 - 1e-12) <= np.exp(theta[N_Z + 1]) <= 1e-3 * (1 + 1e-12)


def test_warm_start_reproduces_the_fit_with_fewer_evaluations() -> None:
    z, y = training_set(41, seed=5)
    bank = GPBank(DOMAIN, SurrogateConfig(restarts=2))
    cold = bank.fit(z[:40], y[:40], warm_start=False)
    again = bank.fit(z[:40], y[:40], warm_start=True)
    for c, w in zip(cold, again, strict=True):
        assert w.warm_start and not c.warm_start
        assert w.log_marginal_likelihood >= c.log_marginal_likelihood - 1e-6
        assert w.n_evaluations < c.n_evaluations / 5
    refit = bank.fit(z, y)  # config.warm_start is the default
    assert all(s.warm_start for s in refit)
    assert sum(s.n_evaluations for s in refit) < sum(s.n_evaluations for s in cold) / 3


def test_warm_start_without_a_previous_fit_is_cold() -> None:
    z, y = training_set(20)
    assert not any(s.warm_start for s in GPBank(DOMAIN).fit(z, y, warm_start=True))


def test_fit_is_reproducible_for_a_seed() -> None:
    z, y = training_set(25)
    a = GPBank(DOMAIN, seed=4).fit(z, y)
    b = GPBank(DOMAIN, seed=4).fit(z, y)
    np.testing.assert_array_equal([s.theta for s in a], [s.theta for s in b])


# --------------------------------------------------------------------------- posterior


@PROPERTY
@given(kernel=st.sampled_from(KERNEL_NAMES), seed=st.integers(0, 10_000))
def test_variance_at_training_points_is_below_noise(kernel: str, seed: int) -> None:
    bank = conditioned_bank(30, kernel, seed)
    z, _ = training_set(30, seed)
    var = bank.predict_variance(z)
    noise = np.exp(bank.theta[:, N_Z + 1]) * bank.output_scale**2
    assert np.all(var >= 0.0)
    assert np.all(var <= noise)
    assert np.all(var.mean(axis=0) >= 0.1 * noise)  # a noisy fit does not interpolate exactly


def test_fitted_variance_at_training_points_is_about_the_noise() -> None:
    z, y = training_set(40, seed=2)
    bank = GPBank(DOMAIN, SurrogateConfig(restarts=1))
    bank.fit(z, y)
    noise = np.exp(bank.theta[:, N_Z + 1]) * bank.output_scale**2
    prior = np.exp(bank.theta[:, N_Z]) * bank.output_scale**2
    # the fitted noise sits near its 1e-10 lower bound: allow rounding relative to the prior
    assert np.all(bank.predict_variance(z) <= noise + 1e-9 * prior)
    assert np.all(np.abs(bank.predict_mean(z) - y) <= 1e-4 * bank.output_scale)  # interpolates


@PROPERTY
@given(
    seed=st.integers(0, 10_000),
    a=st.floats(-1e3, 1e3).filter(lambda v: abs(v) > 1e-3),
    b=st.floats(-1e4, 1e4),
)
def test_predictions_are_in_original_units(seed: int, a: float, b: float) -> None:
    z, y = training_set(25, seed)
    theta = fixed_theta(seed)
    zq = DOMAIN.from_unit(np.random.default_rng(seed + 1).uniform(size=(7, N_Z)))
    unit, scaled = GPBank(DOMAIN), GPBank(DOMAIN)
    unit.condition(z, y, theta)
    scaled.condition(z, a * y + b, theta)
    np.testing.assert_allclose(
        scaled.predict_mean(zq), a * unit.predict_mean(zq) + b, rtol=1e-9, atol=1e-9 * abs(b)
    )
    np.testing.assert_allclose(scaled.predict_variance(zq), a**2 * unit.predict_variance(zq))
    np.testing.assert_allclose(scaled.output_mean, a * unit.output_mean + b, atol=1e-9 * abs(b))


def test_constant_output_is_predicted_constant() -> None:
    z, y = training_set(20)
    y[:, IDX_CM] = 0.25
    bank = GPBank(DOMAIN)
    bank.fit(z, y)
    zq = DOMAIN.from_unit(np.random.default_rng(1).uniform(size=(5, N_Z)))
    np.testing.assert_allclose(bank.pitching_moment(zq), 0.25, atol=1e-12)


# --------------------------------------------------------------------------- fast paths


@PROPERTY
@given(kernel=st.sampled_from(KERNEL_NAMES), seed=st.integers(0, 10_000))
def test_row_paths_equal_the_batch_path(kernel: str, seed: int) -> None:
    bank = conditioned_bank(30, kernel)
    zq = DOMAIN.from_unit(np.random.default_rng(seed).uniform(size=(6, N_Z)))
    batch = bank.predict_mean(zq)
    for i, row in enumerate(zq):
        np.testing.assert_allclose(bank.mean_row(row), batch[i], rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(bank.evaluate(row[None, :]), batch[[i]], rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(
            bank.pitching_moment(row[None, :]), batch[[i], IDX_CM], rtol=1e-10, atol=1e-14
        )
    np.testing.assert_array_equal(bank.evaluate(zq), batch)
    np.testing.assert_allclose(bank.pitching_moment(zq), batch[:, IDX_CM], rtol=1e-10, atol=1e-14)


def test_bank_is_an_aero_provider_with_the_protocol_shapes() -> None:
    bank = conditioned_bank(20)
    zq, _ = training_set(3, seed=7)
    assert isinstance(bank, AeroProvider)
    assert bank.evaluate(zq).shape == (3, N_Y)
    assert bank.evaluate(zq[:1]).shape == (1, N_Y)
    assert bank.pitching_moment(zq).shape == (3,)
    assert bank.pitching_moment(zq[:1]).shape == (1,)
    assert bank.predict_variance(zq).shape == (3, N_Y)


# --------------------------------------------------------------------------- conditioning


@PROPERTY
@given(
    kernel=st.sampled_from(KERNEL_NAMES),
    seed=st.integers(0, 10_000),
    k=st.integers(1, 6),
)
def test_conditioned_variance_equals_refit_with_fixed_hyperparameters(
    kernel: str, seed: int, k: int
) -> None:
    rng = np.random.default_rng(seed)
    bank = conditioned_bank(25, kernel, seed)
    z, y = training_set(25, seed)
    z_extra = DOMAIN.from_unit(rng.uniform(size=(k, N_Z)))
    z_query = np.vstack([DOMAIN.from_unit(rng.uniform(size=(20, N_Z))), z_extra, z[:3]])
    conditioned = bank.conditioned_variance(z_query, z_extra) / bank.output_scale**2

    refit = GPBank(DOMAIN, SurrogateConfig(kernel=kernel))
    any_y = rng.normal(size=(k, N_Y))  # the variance does not depend on the outputs
    refit.condition(np.vstack([z, z_extra]), np.vstack([y, any_y]), bank.theta)
    expected = refit.predict_variance(z_query) / refit.output_scale**2
    np.testing.assert_allclose(conditioned, expected, rtol=1e-10, atol=1e-10)


def test_conditioned_variance_without_extra_points_is_the_variance() -> None:
    bank = conditioned_bank(20)
    zq, _ = training_set(8, seed=3)
    np.testing.assert_array_equal(
        bank.conditioned_variance(zq, np.empty((0, N_Z))), bank.predict_variance(zq)
    )


def test_conditioning_never_increases_the_variance() -> None:
    bank = conditioned_bank(20)
    zq, _ = training_set(50, seed=3)
    extra, _ = training_set(4, seed=4)
    before = bank.predict_variance(zq)
    after = bank.conditioned_variance(zq, extra)
    noise = np.exp(bank.theta[:, N_Z + 1]) * bank.output_scale**2
    assert np.all(after <= before + 1e-15)
    assert np.all(bank.conditioned_variance(extra, extra) <= noise)


# --------------------------------------------------------------------------- robustness


def test_fewer_than_two_points_is_a_value_error() -> None:
    z, y = training_set(1)
    with pytest.raises(ValueError, match="at least 2"):
        GPBank(DOMAIN).fit(z, y)


@pytest.mark.parametrize("output", range(N_Y))
def test_non_finite_output_is_a_value_error_naming_it(output: int) -> None:
    z, y = training_set(10)
    y[4, output] = np.nan
    with pytest.raises(ValueError, match=rf"output {Y_NAMES[output]} .*row 4"):
        GPBank(DOMAIN).fit(z, y)


def test_non_finite_input_and_wrong_shapes_are_value_errors() -> None:
    z, y = training_set(10)
    z[2, 1] = np.inf
    with pytest.raises(ValueError, match="input mach"):
        GPBank(DOMAIN).fit(z, y)
    with pytest.raises(ValueError, match="shape"):
        GPBank(DOMAIN).fit(z[:, :5], y)
    with pytest.raises(ValueError, match="shape"):
        GPBank(DOMAIN).fit(z, y[:-1])


def test_unfitted_bank_refuses_to_predict() -> None:
    with pytest.raises(RuntimeError, match="not been fitted"):
        GPBank(DOMAIN).evaluate(np.zeros((1, N_Z)))


def test_cholesky_adds_jitter_to_a_singular_matrix() -> None:
    v = np.random.default_rng(0).normal(size=(5, 2))
    K = v @ v.T  # rank 2
    L, jitter = cholesky_with_jitter(K)
    assert jitter > 0.0
    np.testing.assert_allclose(L @ L.T, K + jitter * np.eye(5), atol=1e-12)


def test_duplicated_points_with_tiny_noise_still_fit() -> None:
    z, y = training_set(15)
    z, y = np.vstack([z, z]), np.vstack([y, y])
    theta = fixed_theta()
    theta[:, :N_Z] = np.log(50.0)  # nearly flat RBF: K is numerically singular
    theta[:, N_Z + 1] = np.log(1e-10)
    bank = GPBank(DOMAIN, SurrogateConfig(kernel="rbf"))
    bank.condition(z, y, theta)
    assert np.all(np.isfinite(bank.predict_mean(z)))
    assert np.all(np.isfinite(bank.fit(z, y)[0].theta))


# --------------------------------------------------------------------------- incremental update


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("k", [1, 4, 17])
def test_update_matches_full_factorisation_and_sklearn(kernel: str, k: int) -> None:
    """Growing the factor by k points equals conditioning from scratch and scikit-learn."""
    z, y = training_set(50 + k, seed=3)
    theta = fixed_theta(3)
    grown = GPBank(DOMAIN, SurrogateConfig(kernel=kernel))
    grown.condition(z[:50], y[:50], theta)
    grown.update(z, y)
    full = GPBank(DOMAIN, SurrogateConfig(kernel=kernel))
    full.condition(z, y, theta)
    for a, b in zip(grown._state().factors, full._state().factors, strict=True):
        np.testing.assert_allclose(a.chol, b.chol, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.alpha, b.alpha, rtol=1e-8, atol=1e-10)
        assert a.log_marginal_likelihood == pytest.approx(b.log_marginal_likelihood, rel=1e-10)
    zq = DOMAIN.from_unit(np.random.default_rng(4).uniform(size=(30, N_Z)))
    mean, var = grown.predict_mean(zq), grown.predict_variance(zq)
    for j in range(N_Y):
        gp = sklearn_gp(kernel, theta[j], DOMAIN.to_unit(z), y[:, j])
        sk_mean, sk_std = gp.predict(DOMAIN.to_unit(zq), return_std=True)
        sk_var = sk_std**2 - np.exp(theta[j, N_Z + 1]) * y[:, j].std() ** 2
        np.testing.assert_allclose(mean[:, j], sk_mean, rtol=1e-7, err_msg=Y_NAMES[j])
        np.testing.assert_allclose(var[:, j], sk_var, rtol=1e-6, atol=1e-12, err_msg=Y_NAMES[j])


def test_update_without_new_points_keeps_the_posterior() -> None:
    z, y = training_set(30, seed=12)
    bank = GPBank(DOMAIN)
    bank.condition(z, y, fixed_theta(12))
    before = bank.predict_mean(z[:5]), bank.predict_variance(z[:5])
    bank.update(z, y)  # e.g. a decision after a failed job: no new successful row
    np.testing.assert_allclose(bank.predict_mean(z[:5]), before[0], rtol=1e-12)
    np.testing.assert_allclose(bank.predict_variance(z[:5]), before[1], rtol=1e-9, atol=1e-15)
    assert bank.state_dict()["factor_sizes"] == [30]


def test_update_that_is_not_an_extension_conditions_from_scratch() -> None:
    z, y = training_set(40, seed=5)
    bank = GPBank(DOMAIN)
    bank.condition(z[:30], y[:30], fixed_theta(5))
    bank.update(z[::-1], y[::-1])  # same points, another order: not a grown prefix
    full = GPBank(DOMAIN)
    full.condition(z[::-1], y[::-1], fixed_theta(5))
    zq = DOMAIN.from_unit(np.random.default_rng(6).uniform(size=(10, N_Z)))
    np.testing.assert_allclose(bank.predict_mean(zq), full.predict_mean(zq), rtol=1e-10)
    assert bank.n_train == 40


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_projected_gradient_matches_the_likelihood_gradient(kernel: str) -> None:
    """The gradient from the existing factor is that of :func:`log_marginal_likelihood`
    (itself checked against scikit-learn above), and ~0 right after a fit (interior)."""
    z, y = training_set(35, seed=7)
    theta = fixed_theta(7)
    bank = GPBank(DOMAIN, SurrogateConfig(kernel=kernel))
    bank.condition(z, y, theta)
    sq_diff = squared_differences(DOMAIN.to_unit(z))
    grad = bank.projected_gradient()
    for j in range(N_Y):
        _, expected = log_marginal_likelihood(
            theta[j], sq_diff, standardised(y[:, j]), KERNELS[kernel]
        )
        np.testing.assert_allclose(grad[j], expected, rtol=1e-7, atol=1e-8)
    bank.fit(z, y, warm_start=False)
    interior = (bank.theta > bank.bounds[:, 0] + 1e-3) & (bank.theta < bank.bounds[:, 1] - 1e-3)
    fitted = bank.projected_gradient()
    assert np.abs(fitted[interior]).max() < 1e-2 * np.abs(grad).max()


def test_state_dict_restores_the_fit_counter_and_hyperparameters() -> None:
    z, y = training_set(30, seed=8)
    bank = GPBank(DOMAIN, seed=2)
    bank.fit(z, y)
    bank.fit(z, y)
    again = GPBank(DOMAIN, seed=2)
    again.load_state(json.loads(json.dumps(bank.state_dict())), z, y)
    assert again.fit_count == bank.fit_count == 2
    np.testing.assert_array_equal(again.theta, bank.theta)
    z2, y2 = training_set(34, seed=9)
    np.testing.assert_array_equal(
        [s.theta for s in again.fit(z2, y2)], [s.theta for s in bank.fit(z2, y2)]
    )


def test_every_batch_method_runs_with_the_blas_thread_policy() -> None:
    """The kernel profile records BLAS's thread count while each batch method runs."""
    from dataclasses import replace as dc_replace

    from threadpoolctl import threadpool_info, threadpool_limits

    from altraj.orchestrator.core.gp import BLAS_THREADS

    seen: list[int] = []

    def spying(profile):
        def wrapped(s):
            seen.extend(
                lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"
            )
            return profile(s)

        return wrapped

    z, y = training_set(30, seed=11)
    bank = GPBank(DOMAIN)
    kernel = bank.kernel
    bank.kernel = dc_replace(kernel, profile=spying(kernel.profile))
    zq = z[:5]
    with threadpool_limits(limits=2, user_api="blas"):
        for call in (
            lambda: bank.condition(z[:25], y[:25], fixed_theta(11)),
            lambda: bank.update(z, y),
            lambda: bank.predict_mean(zq),
            lambda: bank.predict_variance(zq),
            lambda: bank.conditioned_variance(zq, z[:2] + 1.0),
        ):
            seen.clear()
            call()
            assert seen and set(seen) == {BLAS_THREADS}
