"""The GP fit's stopping rule (gp.StallRule) and its concurrent fit and gradient check
(surrogate.fit_threads)."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core import gp
from altraj.orchestrator.core.gp import (
    IDX_LOG_NOISE,
    IDX_LOG_SIGNAL,
    N_THETA,
    STALL_RULE,
    GPBank,
    StallRule,
    fit_threads,
    log_marginal_likelihood,
    squared_differences,
)
from altraj.orchestrator.core.kernels import MATERN52, RBF

DOMAIN = DomainConfig().to_domain()
TIGHT = {"ftol": 1e-15, "gtol": 1e-10, "maxiter": 2000}
"""L-BFGS-B run to convergence at rounding level: the reference optimum."""


def gp_draw(n: int, seed: int, noise: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit-cube inputs x (n, 6), a standardised draw y (n,) of a Matérn-5/2 GP with
    length scales 0.4-1.2, s2 = 1 and noise variance ``noise``, and that GP's theta."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(size=(n, 6))
    theta = np.r_[np.log(rng.uniform(0.4, 1.2, 6)), 0.0, np.log(noise)]
    sq_diff = squared_differences(x)
    s = (MATERN52.distance_factor * np.exp(-2.0 * theta[:6])) @ sq_diff
    K = MATERN52.profile(s).reshape(n, n) + noise * np.eye(n)
    y = np.linalg.cholesky(K) @ rng.standard_normal(n)
    return x, (y - y.mean()) / y.std(), theta


def bounds() -> np.ndarray:
    b = np.empty((N_THETA, 2))
    b[:6] = np.log((1e-2, 1e2))
    b[IDX_LOG_SIGNAL] = np.log((1e-5, 1e5))
    b[IDX_LOG_NOISE] = np.log((1e-10, 1e-2))
    return b


def lml(theta: np.ndarray, x: np.ndarray, y: np.ndarray) -> float:
    return log_marginal_likelihood(theta, squared_differences(x), y, MATERN52)[0]


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("noise", [1e-8, 1e-4])
def test_the_stall_rule_ends_within_a_few_hundredths_of_a_nat_of_the_tight_optimum(
    seed: int, noise: float
) -> None:
    """A warm start (theta off by 0.1 in every log unit) stopped by the stall rule ends
    within 0.05 nats (a likelihood ratio of 1.05) of an L-BFGS-B run to rounding-level
    tolerances. Where the LML is smooth it can stop ~0.02 nats short on a ridge along
    which the noise variance drifts over decades towards its bound (seeds 0 and 1 at
    noise 1e-4: 0.019 and 0.010 nats); the single-stall rule without the restart it
    now makes stopped 110 nats short on the bench DoE (docs/surrogate.md)."""
    x, y, truth = gp_draw(150, seed, noise)
    sq_diff = squared_differences(x)
    start = np.clip(truth + 0.1, bounds()[:, 0], bounds()[:, 1])[None, :]
    tight, _ = gp._maximise_lml(sq_diff, y, MATERN52, bounds(), start, TIGHT, stall=None)
    stalled, _ = gp._maximise_lml(sq_diff, y, MATERN52, bounds(), start, {"ftol": 1e-7})
    assert lml(stalled, x, y) >= lml(tight, x, y) - 0.05


def test_a_near_evaluation_that_gains_little_stalls_and_one_that_gains_more_does_not() -> None:
    x, y, truth = gp_draw(40, 3, 1e-4)
    objective = gp._Objective(squared_differences(x), y, MATERN52, STALL_RULE)
    objective(truth)
    away = truth.copy()
    away[0] += 10 * STALL_RULE.step
    objective(away)  # not near the best: evaluated whatever it gains
    best = objective.best_theta.copy()
    near = best.copy()
    near[1] += 0.5 * STALL_RULE.step
    with pytest.raises(gp._Stalled):
        objective(near)  # a 5e-5 step gains far less than 1e-3 nats
    generous = gp._Objective(squared_differences(x), y, MATERN52, StallRule(step=1.0, gain=-1e9))
    generous(truth)
    generous(away)  # near by its step, but every evaluation counts as a gain: no stall
    assert generous.evaluations == 2


@pytest.mark.parametrize("noise", [1e-10, 1e-4])
def test_the_fit_returns_the_best_theta_it_evaluated(
    noise: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Not scipy's last iterate, which after a line search failed in rounding noise can
    be worse than the start."""
    x, y, truth = gp_draw(120, 4, noise)
    seen: list[tuple[float, np.ndarray]] = []

    def recorded(theta: np.ndarray, *args: object) -> tuple[float, np.ndarray]:
        value, grad = log_marginal_likelihood(theta, *args)  # type: ignore[arg-type]
        seen.append((value, theta.copy()))
        return value, grad

    monkeypatch.setattr(gp, "log_marginal_likelihood", recorded)
    starts = np.clip(truth + np.array([[-0.2], [0.3]]), bounds()[:, 0], bounds()[:, 1])
    sq_diff = squared_differences(x)
    theta, evaluations = gp._maximise_lml(sq_diff, y, MATERN52, bounds(), starts, {"ftol": 1e-7})
    _, best_theta = max(seen, key=lambda pair: pair[0])
    assert evaluations == len(seen)
    np.testing.assert_array_equal(theta, best_theta)


def test_a_concurrent_fit_equals_the_serial_one_to_the_bit(monkeypatch) -> None:
    monkeypatch.setattr(gp, "THREADED_FIT_POINTS", 0)  # threads at this n too
    rng = np.random.default_rng(5)
    u = rng.uniform(size=(45, 6))
    z = DOMAIN.from_unit(u)
    y = np.column_stack([np.sin(3 * u[:, 0]), u[:, 1] ** 2, np.cos(u[:, 2] * u[:, 3]), u[:, 4]])
    banks = [GPBank(DOMAIN, SurrogateConfig(fit_threads=t, restarts=1), seed=2) for t in (1, 4)]
    assert [bank.threads for bank in banks] == [1, 4]
    for warm in (False, True):
        serial, threaded = (
            bank.fit(z[: 40 + 5 * warm], y[: 40 + 5 * warm], warm) for bank in banks
        )
        for a, b in zip(serial, threaded, strict=True):
            np.testing.assert_array_equal(a.theta, b.theta)
            assert a.log_marginal_likelihood == b.log_marginal_likelihood
            assert a.n_evaluations == b.n_evaluations
    np.testing.assert_array_equal(banks[0].predict_variance(z), banks[1].predict_variance(z))
    np.testing.assert_array_equal(banks[0].projected_gradient(), banks[1].projected_gradient())


def test_fit_threads_default_to_the_usable_cpus_at_most_one_per_output() -> None:
    assert fit_threads(1) == 1
    assert fit_threads(9) == 4
    assert 1 <= fit_threads(0) <= 4
    assert GPBank(DOMAIN).threads == fit_threads(0)


def test_lml_falls_back_to_jitter_where_k_is_singular() -> None:
    """Duplicated points and a tiny noise: the in-place factorisation fails, and the value
    is then that of the jittered factor (:func:`gp._factor`)."""
    x, y, theta = gp_draw(20, 6, 1e-10)
    x, y = np.vstack([x, x]), np.r_[y, y]
    theta[:6] = np.log(5.0)
    theta[IDX_LOG_NOISE] = np.log(1e-30)  # duplicated rows: K + 1e-30 I is singular
    n = x.shape[0]
    s = (RBF.distance_factor * np.exp(-2.0 * theta[:6])) @ squared_differences(x)
    K = np.exp(theta[IDX_LOG_SIGNAL]) * RBF.profile(s).reshape(n, n)
    factor = gp._factor(K, np.exp(theta[IDX_LOG_NOISE]), y)
    assert factor.jitter > 0.0
    value, grad = log_marginal_likelihood(theta, squared_differences(x), y, RBF)
    assert value == factor.log_marginal_likelihood
    assert np.all(np.isfinite(grad))
