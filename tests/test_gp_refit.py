"""The re-optimisation's cheaper evaluation (gp.UpperPairs: the kernel on the pairs
a <= b only) and the warm start's short first step (gp.WARM_FIRST_STEP)."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core import gp
from altraj.orchestrator.core.gp import (
    WARM_FIRST_STEP,
    GPBank,
    UpperPairs,
    log_marginal_likelihood,
    squared_differences,
)
from altraj.orchestrator.core.kernels import MATERN52, RBF

DOMAIN = DomainConfig().to_domain()


def training(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.uniform(size=(n, 6))
    y = np.column_stack(
        [np.sin(3 * u[:, 0]) + u[:, 1], u[:, 1] * u[:, 2], np.cos(2 * u[:, 3]), u[:, 4] + u[:, 5]]
    )
    return DOMAIN.from_unit(u), y


def test_the_pairs_hold_each_unordered_pair_once_with_weights_that_sum_a_symmetric_matrix() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(size=(7, 3))
    full = squared_differences(x)
    pairs = UpperPairs.of(full)
    assert pairs.n == 7 and pairs.sq.shape == (3, 28)
    rows, cols = np.divmod(pairs.flat, 7)
    assert np.all(rows <= cols) and len(set(pairs.flat.tolist())) == 28
    np.testing.assert_array_equal(pairs.sq, (x[rows] - x[cols]).T ** 2)
    np.testing.assert_array_equal(rows[pairs.diagonal], np.arange(7))
    M = rng.normal(size=(7, 7))
    M += M.T
    assert pairs.weights @ M.ravel()[pairs.flat] == pytest.approx(M.sum(), rel=1e-14)
    assert UpperPairs.of(pairs) is pairs


@pytest.mark.parametrize("kernel", [MATERN52, RBF])
def test_the_pairs_evaluation_equals_a_dense_one_written_out(kernel) -> None:
    """L and dL/dtheta of R&W eqs. 2.30 and 5.9 with K, K^-1 and every dK/dtheta formed
    as dense (n, n) matrices by numpy (the closed forms; scikit-learn's agreement is in
    tests/test_gp.py)."""
    rng = np.random.default_rng(1)
    n = 40
    x = rng.uniform(size=(n, 6))
    y = rng.normal(size=n)
    theta = np.r_[np.log(rng.uniform(0.3, 1.5, 6)), 0.4, np.log(1e-3)]
    lml, grad = log_marginal_likelihood(theta, UpperPairs.of(squared_differences(x)), y, kernel)
    c = kernel.distance_factor * np.exp(-2.0 * theta[:6])
    S = ((x[:, None, :] - x[None, :, :]) ** 2) * c  # (n, n, 6) scaled per dimension
    f, w = kernel.profile_and_weight(S.sum(axis=2))
    signal, noise = np.exp(theta[6]), np.exp(theta[7])
    K = signal * f + noise * np.eye(n)
    K_inv = np.linalg.inv(K)
    alpha = K_inv @ y
    _, logdet = np.linalg.slogdet(K)
    assert lml == pytest.approx(-0.5 * y @ alpha - 0.5 * logdet - 0.5 * n * np.log(2 * np.pi))
    W = np.outer(alpha, alpha) - K_inv
    derivatives = [signal * w * S[:, :, d] for d in range(6)] + [signal * f, noise * np.eye(n)]
    expected = [0.5 * np.sum(W * D) for D in derivatives]
    np.testing.assert_allclose(grad, expected, rtol=1e-9, atol=1e-9)


def first_trial_steps(bank: GPBank, z: np.ndarray, y: np.ndarray, monkeypatch) -> list[float]:
    """For each GP's first L-BFGS-B run of ``bank.fit(z, y)`` (warm), the largest
    component of its first trial step [log units]."""
    trials: dict[float, list[np.ndarray]] = {}

    def recorded(theta, pairs, y_j, kernel):
        trials.setdefault(float(y_j[0]), []).append(np.array(theta))
        return log_marginal_likelihood(theta, pairs, y_j, kernel)

    monkeypatch.setattr(gp, "log_marginal_likelihood", recorded)
    bank.fit(z, y, warm_start=True)
    monkeypatch.undo()
    return [float(np.max(np.abs(t[1] - t[0]))) for t in trials.values() if len(t) > 1]


def test_a_warm_refit_first_tries_a_step_of_about_warm_first_step(monkeypatch) -> None:
    """L-BFGS-B's own first step on a bounded problem is the whole projected gradient,
    |g| ~ 1-30 nats per log unit near an optimum: log units away, then backtracking.
    The warm start's first trial moves theta by WARM_FIRST_STEP to within the factor 2
    of its power-of-two scale."""
    z, y = training(120, 2)
    bank = GPBank(DOMAIN, SurrogateConfig(fit_threads=1), seed=0)
    bank.fit(z[:116], y[:116], warm_start=False)
    steps = first_trial_steps(bank, z, y, monkeypatch)
    assert len(steps) == 4
    assert all(0.5 * WARM_FIRST_STEP <= step <= 2.0 * WARM_FIRST_STEP for step in steps), steps


def test_a_cold_fit_keeps_lbfgsb_s_own_first_step(monkeypatch) -> None:
    z, y = training(60, 3)
    bank = GPBank(DOMAIN, SurrogateConfig(fit_threads=1, restarts=0), seed=0)
    trials: list[np.ndarray] = []

    def recorded(theta, *args):
        trials.append(np.array(theta))
        return log_marginal_likelihood(theta, *args)

    monkeypatch.setattr(gp, "log_marginal_likelihood", recorded)
    bank.fit(z, y, warm_start=False)
    assert np.max(np.abs(trials[1] - trials[0])) > 10 * WARM_FIRST_STEP


@pytest.mark.parametrize("kernel", [MATERN52, RBF])
def test_the_training_gram_is_the_cross_gram_to_the_bit(kernel) -> None:
    """The factor a fit or a conditioning installs is that of _gram(x, x), to the bit,
    with the kernel evaluated on half the pairs."""
    rng = np.random.default_rng(4)
    x = rng.uniform(size=(57, 6))
    scale = rng.uniform(0.5, 4.0, 6)
    K = gp._training_gram(x, scale, 2.5, kernel)
    np.testing.assert_array_equal(K, gp._gram(x, x, scale, 2.5, kernel))


def test_the_check_from_stored_pair_weights_equals_one_computing_them_to_the_bit(
    monkeypatch,
) -> None:
    """The gradient policy's loop: check, grow by 4 points, check... with the pairs' kernel
    weights kept between checks in the inverses' spare triangle, against banks grown the
    same way whose checks compute every weight; then a re-optimisation (theta moves)
    must not reuse them."""
    monkeypatch.setattr(gp, "GRADIENT_BLOCK", 256)  # row blocks of 3-4 points: many blocks
    z, y = training(76, 5)
    bank = GPBank(DOMAIN, SurrogateConfig(fit_threads=1), seed=0)
    bank.fit(z[:60], y[:60], warm_start=False)
    bank.keep_inverses()
    for n in (64, 68, 72):
        bank.projected_gradient()
        bank.update(z[:n], y[:n])
        grown = GPBank(DOMAIN, SurrogateConfig(fit_threads=1), seed=0)
        grown.load_state(bank.state_dict(), z[:n], y[:n])  # the same factors, no weights kept
        assert grown._state().factors[0].weights_kept == 0
        assert bank._state().factors[0].weights_kept == n - 4
        np.testing.assert_array_equal(bank.projected_gradient(), grown.projected_gradient())
        assert bank._state().factors[0].weights_kept == n
    bank.fit(z, y, warm_start=True)
    assert all(factor.weights_kept == 0 for factor in bank._state().factors)
    refitted = GPBank(DOMAIN, SurrogateConfig(fit_threads=1), seed=0)
    refitted.keep_inverses()
    refitted.condition(z, y, bank.theta)
    np.testing.assert_array_equal(bank.projected_gradient(), refitted.projected_gradient())
