"""Incremental update policies: when a growing training set re-optimises the GP
hyperparameters (orchestrator/core/updating.py)."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.common.domain import N_Z, Y_NAMES
from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core.gp import N_THETA, GPBank
from altraj.orchestrator.core.updating import (
    UPDATE_POLICIES,
    EveryK,
    GradientCheck,
    UpdateState,
)

DOMAIN = DomainConfig().to_domain()


def data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 6-D -> 4 function of different output scales on random unit-cube points."""
    u = np.random.default_rng(seed).uniform(size=(n, N_Z))
    y = np.column_stack(
        [
            np.sin(3 * u[:, 0]) + u[:, 1] ** 2,
            np.cos(2 * u[:, 2] * u[:, 3]) + u[:, 0],
            0.01 * (u[:, 4] - u[:, 5] ** 3),
            40.0 + 10.0 * np.exp(u[:, 1]),
        ]
    )
    return DOMAIN.from_unit(u), y


def state(updates: int, gradient: float = 0.0, n: int = 100) -> UpdateState:
    return UpdateState(updates, n, 4, lambda: np.full((len(Y_NAMES), N_THETA), gradient))


def policy(name: str, **surrogate):
    return UPDATE_POLICIES.get(name)(SurrogateConfig(update_policy=name, **surrogate))


def test_every_k_reoptimises_on_the_kth_update() -> None:
    every = policy("every_k", reoptimise_every=3)
    assert isinstance(every, EveryK)
    assert [every.should_reoptimise(state(i)) for i in (1, 2, 3)] == [False, False, True]


def test_gradient_check_reoptimises_on_a_large_gradient_or_the_interval() -> None:
    check = policy("gradient", gradient_tolerance=0.02, reoptimise_every=5)
    assert isinstance(check, GradientCheck)
    assert not check.should_reoptimise(state(1, gradient=1.0, n=100))  # 0.01 per point
    assert check.should_reoptimise(state(1, gradient=3.0, n=100))  # 0.03 per point
    assert check.should_reoptimise(state(5, gradient=0.0))


def test_the_gradient_policy_refits_when_the_data_move_the_optimum() -> None:
    """Hyperparameters fitted on 30 points of one function, then 30 points of a much
    rougher one: the gradient check sees it on the first update."""
    z, y = data(30, seed=1)
    bank = GPBank(DOMAIN, seed=1)
    check = policy("gradient", gradient_tolerance=0.02, reoptimise_every=100)
    check.update(bank, z, y)
    u = np.random.default_rng(2).uniform(size=(30, N_Z))
    rough = np.column_stack([np.sin(40 * u[:, 0] * u[:, 1])] * 4) * [1, 1, 0.01, 10]
    check.update(bank, np.vstack([z, DOMAIN.from_unit(u)]), np.vstack([y, rough + y.mean(0)]))
    assert check.reoptimised


@pytest.mark.parametrize("name", ["every_k", "gradient"])
def test_between_reoptimisations_the_bank_is_conditioned_at_fixed_theta(name: str) -> None:
    z, y = data(45, seed=2)
    bank = GPBank(DOMAIN, seed=1)
    incremental = policy(name, reoptimise_every=3, gradient_tolerance=1e9)
    incremental.update(bank, z[:30], y[:30])
    theta = bank.theta
    flags = []
    for n in (33, 36, 39):
        incremental.update(bank, z[:n], y[:n])
        flags.append(incremental.reoptimised)
        if n == 36:
            reference = GPBank(DOMAIN)
            reference.condition(z[:36], y[:36], theta)
            np.testing.assert_array_equal(bank.theta, theta)
            np.testing.assert_allclose(
                bank.predict_mean(z[40:]), reference.predict_mean(z[40:]), rtol=1e-9
            )
    assert flags == [False, False, True]


def test_policy_and_bank_state_restore_the_next_update() -> None:
    z, y = data(50, seed=3)
    first_bank, first = GPBank(DOMAIN, seed=4), policy("every_k", reoptimise_every=2)
    first.update(first_bank, z[:30], y[:30])
    first.update(first_bank, z[:34], y[:34])
    second_bank, second = GPBank(DOMAIN, seed=4), policy("every_k", reoptimise_every=2)
    second_bank.load_state(first_bank.state_dict(), z[:40], y[:40])
    second.load_state(first.state_dict())
    first.update(first_bank, z[:40], y[:40])
    second.update(second_bank, z[:40], y[:40])
    assert first.reoptimised and second.reoptimised
    np.testing.assert_allclose(first_bank.theta, second_bank.theta, rtol=1e-9)
