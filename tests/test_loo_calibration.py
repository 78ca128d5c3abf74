"""Leave-one-out recalibration: the closed forms against refits without the point, the
calibrated predictive's coverage on GP draws, and the local factor where the GP is
confidently wrong."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process import kernels as sk_kernels
from test_calibration import UNIT, Z90, gp_draw

from altraj.common.domain import N_Y, N_Z
from altraj.orchestrator.config import ConfigError, SurrogateConfig, parse_config
from altraj.orchestrator.core.calibration import (
    HyperparameterMixture,
    hyperparameter_mixture,
    mixture_covariance,
)
from altraj.orchestrator.core.gp import GPBank, squared_differences
from altraj.orchestrator.core.loo_calibration import (
    PREDICTIVE_CALIBRATIONS,
    _explained_shares,
    _innovations_of_factor,
    loo_moments,
    loo_z_squared,
    prequential_z_squared,
)
from altraj.orchestrator.core.stacked_gp import factorise

THETA_ROW = np.r_[np.log([0.5, 0.7, 0.9, 1.2, 2.0, 3.0]), np.log(1.3), np.log(1e-4)]


def fixed_bank(n: int, seed: int = 0) -> tuple[GPBank, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(size=(n, N_Z))
    y = np.column_stack(
        [np.sin(3 * x[:, 0]) + x[:, 1], np.cos(2 * x[:, 2]), x[:, 0] * x[:, 3], np.exp(x[:, 4])]
    )
    bank = GPBank(UNIT, SurrogateConfig())
    theta = np.repeat(THETA_ROW[None], N_Y, axis=0)
    theta[:, :N_Z] += rng.normal(0.0, 0.2, size=(N_Y, N_Z))  # a different GP per output
    bank.condition(x, y, theta)
    return bank, x, (y - y.mean(axis=0)) / y.std(axis=0)


def refit_without(bank: GPBank, x: np.ndarray, y_std: np.ndarray, i: int, j: int, query):
    """scikit-learn GP of output j at the bank's hyperparameters (fixed) on all points but
    i, standardised units of the full set: the brute force the closed forms shortcut."""
    return refit_on(bank, x, y_std, np.arange(len(x)) != i, j, query)


def refit_on(bank: GPBank, x: np.ndarray, y_std: np.ndarray, keep, j: int, query):
    """:func:`refit_without` on the points ``keep`` (index or mask)."""
    theta = bank.theta[j]
    kernel = sk_kernels.ConstantKernel(np.exp(theta[N_Z]), "fixed") * sk_kernels.Matern(
        np.exp(theta[:N_Z]), "fixed", nu=2.5
    ) + sk_kernels.WhiteKernel(bank.noise_variance[j], "fixed")
    gp = GaussianProcessRegressor(kernel, alpha=0.0, normalize_y=False, optimizer=None)
    return gp.fit(x[keep], y_std[keep, j]).predict(query, return_cov=True)


def test_closed_form_loo_equals_refits_without_each_point():
    bank, x, y_std = fixed_bank(25)
    residual, variance = loo_moments(bank)
    for j in range(N_Y):
        for i in range(len(x)):
            mean, cov = refit_without(bank, x, y_std, i, j, x[i : i + 1])
            assert residual[i, j] == pytest.approx(y_std[i, j] - mean[0], rel=1e-6, abs=1e-8)
            assert variance[i, j] == pytest.approx(cov[0, 0], rel=1e-6)


def test_one_step_ahead_residuals_equal_refits_on_the_preceding_points():
    """y_i - E[y_i | y_<i] and Var[y_i | y_<i] from the Cholesky factor equal a
    scikit-learn GP fitted on the first i points (hyperparameters fixed)."""
    bank, x, y_std = fixed_bank(18, seed=2)
    for j in (0, 3):
        residual, variance = _innovations_of_factor(bank.cholesky_factor(j), bank.weights[:, j])
        for i in range(1, len(x)):
            mean, cov = refit_on(bank, x, y_std, np.arange(i), j, x[i : i + 1])
            assert residual[i] == pytest.approx(y_std[i, j] - mean[0], rel=1e-6, abs=1e-8)
            assert variance[i] == pytest.approx(cov[0, 0], rel=1e-6)


def test_prequential_factor_counts_only_the_points_after_the_initial_design():
    bank, x, _ = fixed_bank(20, seed=4)
    z = x[:3]
    z2 = prequential_z_squared(bank, None)
    none_after = PREDICTIVE_CALIBRATIONS.get("prequential")(20).variance_factors(bank, None, z)
    np.testing.assert_array_equal(none_after, 1.0)  # nothing after the design: factor 1
    five = PREDICTIVE_CALIBRATIONS.get("prequential")(15).variance_factors(bank, None, z)
    np.testing.assert_allclose(five[:, 0], (1.0 + z2[15:].sum(axis=0)) / 6.0)


def test_explained_shares_equal_the_leave_one_out_posterior_correlation():
    """rho_i^2(u) = Cov_-i(f(u), y_i)^2 / (var_-i(f(u)) var_-i(y_i)), by refitting."""
    bank, x, y_std = fixed_bank(20, seed=1)
    u = np.random.default_rng(5).uniform(size=(3, N_Z))
    for j in (0, 2):
        shares = _explained_shares(bank, j, u)  # (3, n)
        for i in range(len(x)):
            _, cov = refit_without(bank, x, y_std, i, j, np.vstack([u, x[i : i + 1]]))
            latent = np.diag(cov)[:3] - bank.noise_variance[j]
            brute = cov[:3, 3] ** 2 / (latent * cov[3, 3])
            np.testing.assert_allclose(shares[:, i], brute, rtol=1e-5, atol=1e-9)


def test_mixture_z_squared_of_a_single_draw_is_the_plug_in_one():
    bank, x, _ = fixed_bank(15)
    y = np.column_stack([np.sin(x[:, 0]), x[:, 1], x[:, 2] ** 2, x[:, 3]])
    bank.condition(x, y, bank.theta)
    y_std = (y - bank.output_mean) / bank.output_scale
    sq_diff = squared_differences(bank.training_inputs)
    factors = tuple(
        factorise(bank.theta[j][None], sq_diff, y_std[:, j], bank.kernel) for j in range(N_Y)
    )
    one = HyperparameterMixture(bank, factors, np.ones((1, N_Y)), x, y)
    np.testing.assert_allclose(loo_z_squared(bank, one), loo_z_squared(bank, None), rtol=1e-6)
    np.testing.assert_allclose(
        prequential_z_squared(bank, one), prequential_z_squared(bank, None), rtol=1e-6
    )


def calibrated_coverage(name: str, n: int, reps: int, seed: int) -> float:
    """Fraction of GP-draw test values in the nominal 90 % interval of the mixture
    predictive rescaled by calibration ``name`` (tests/test_calibration.py's setting)."""
    rng = np.random.default_rng(seed)
    calibration = PREDICTIVE_CALIBRATIONS.get(name)()
    inside = []
    for rep in range(reps):
        X, Y, Xt, Yt = gp_draw(rng, n, 100)
        bank = GPBank(UNIT, SurrogateConfig(restarts=2), seed=rep)
        bank.fit(X, Y, warm_start=False)
        mixture = hyperparameter_mixture(bank, X, Y, 32, rng)
        cov = calibration.calibrate(bank, mixture, Xt, mixture_covariance(bank, mixture, Xt))
        sd = np.sqrt(np.stack([np.diag(c) for c in cov], axis=1))
        inside.append(np.abs(Yt - bank.predict_mean(Xt)) < Z90 * sd)
    return float(np.mean(inside))


@pytest.mark.parametrize("name", ["loo-kriging"])
def test_calibrated_predictive_keeps_its_nominal_coverage_on_gp_draws(name: str):
    assert 0.84 <= calibrated_coverage(name, n=30, reps=6, seed=3) <= 0.96


def test_kriging_factor_inflates_where_the_gp_is_confidently_wrong():
    """A function smooth but for a fast ripple in x0 > 0.8, seen by 8 of 60 training
    points: the length scale follows the smooth majority, so the GP is confidently wrong
    on the ripple (its interval holds 17-44 % there). The ripple points' LOO residuals
    are large, so the factor grows there (not elsewhere) and so does the coverage."""
    rough_cov, calibrated_cov, ratios = [], [], []
    for seed in range(3):
        rng = np.random.default_rng(seed)

        def f(x):
            ripple = np.where(x[:, 0] > 0.8, 0.1 * np.sin(60.0 * (x[:, 0] - 0.8)), 0.0)
            return np.column_stack([np.sin(2 * x[:, 0]) + x[:, 1] + ripple, x[:, 1:4]])

        X = rng.uniform(size=(60, N_Z))
        X[:52, 0] *= 0.8
        X[52:, 0] = 0.8 + 0.2 * X[52:, 0]
        bank = GPBank(UNIT, SurrogateConfig(restarts=2), seed=0)
        bank.fit(X, f(X), warm_start=False)
        mixture = hyperparameter_mixture(bank, X, f(X), 32, rng)
        Xt = rng.uniform(size=(400, N_Z))
        rough = Xt[:, 0] > 0.8
        calibration = PREDICTIVE_CALIBRATIONS.get("loo-kriging")()
        factors = calibration.variance_factors(bank, mixture, Xt)[0]
        ratios.append(np.median(factors[rough]) / np.median(factors[~rough]))
        var = np.diag(mixture_covariance(bank, mixture, Xt)[0])
        err = np.abs(f(Xt)[:, 0] - bank.predict_mean(Xt)[:, 0])
        rough_cov.append(np.mean(err[rough] < Z90 * np.sqrt(var[rough])))
        calibrated_cov.append(np.mean(err[rough] < Z90 * np.sqrt(var * factors)[rough]))
    assert max(rough_cov) < 0.6, rough_cov  # the case: confidently wrong on the ripple
    assert min(ratios) > 2.0, ratios
    assert np.mean(calibrated_cov) > np.mean(rough_cov) + 0.08, (rough_cov, calibrated_cov)


def test_an_unknown_calibration_is_one_config_error():
    with pytest.raises(ConfigError, match="predictive calibration 'bogus'"):
        parse_config({"surrogate": {"predictive_calibration": "bogus"}}, "test")
