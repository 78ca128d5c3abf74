"""Update policies: when a growing training set re-optimises the GP hyperparameters."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.common.domain import N_Z
from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core.gp import GPBank
from altraj.orchestrator.core.update_policies import (
    UPDATE_POLICIES,
    EveryK,
    GradientCheck,
    SurrogateUpdater,
    UpdateState,
    policy_from_config,
)
from tests.test_gp import outputs

DOMAIN = DomainConfig().to_domain()


def data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    u = np.random.default_rng(seed).uniform(size=(n, N_Z))
    return DOMAIN.from_unit(u), outputs(u)


def state(updates: int, gradient: float = 0.0, n: int = 100) -> UpdateState:
    return UpdateState(updates, n, 4, lambda: np.full((4, 8), gradient))


def test_policies_are_chosen_by_name_from_the_config() -> None:
    for name, cls in UPDATE_POLICIES.items():
        assert isinstance(policy_from_config(SurrogateConfig(update_policy=name)), cls)


def test_every_k_reoptimises_on_the_kth_update() -> None:
    policy = EveryK(3)
    assert [policy.should_reoptimise(state(i)) for i in (1, 2, 3)] == [False, False, True]


def test_gradient_check_reoptimises_on_a_large_gradient_or_the_interval() -> None:
    policy = GradientCheck(tolerance=0.02, max_interval=5)
    assert not policy.should_reoptimise(state(1, gradient=1.0, n=100))  # 0.01 / point
    assert policy.should_reoptimise(state(1, gradient=3.0, n=100))  # 0.03 / point
    assert policy.should_reoptimise(state(5, gradient=0.0))


def test_always_refits_exactly_as_a_plain_fit() -> None:
    z, y = data(40)
    updater = SurrogateUpdater(GPBank(DOMAIN, seed=1), policy_from_config(SurrogateConfig()))
    plain = GPBank(DOMAIN, seed=1)
    for n in (30, 34, 38):
        updater.refresh(z[:n], y[:n])
        plain.fit(z[:n], y[:n])
        np.testing.assert_array_equal(updater.bank.theta, plain.theta)
        assert updater.last_reoptimised


@pytest.mark.parametrize("name", ["every_k", "gradient"])
def test_between_reoptimisations_the_bank_is_conditioned_at_fixed_theta(name: str) -> None:
    z, y = data(45, seed=2)
    config = SurrogateConfig(update_policy=name, reoptimise_every=3, gradient_tolerance=1e9)
    updater = SurrogateUpdater(GPBank(DOMAIN, seed=1), policy_from_config(config))
    updater.refresh(z[:30], y[:30])
    theta = updater.bank.theta
    flags = []
    for n in (33, 36, 39):
        updater.refresh(z[:n], y[:n])
        flags.append(updater.last_reoptimised)
    assert flags == [False, False, True]
    reference = GPBank(DOMAIN)
    reference.condition(z[:36], y[:36], theta)  # what the bank was after the 2nd update
    updater.bank.condition(z[:36], y[:36], theta)
    zq = z[40:]
    np.testing.assert_allclose(updater.bank.predict_mean(zq), reference.predict_mean(zq))


def test_state_round_trip_restores_the_next_refresh() -> None:
    z, y = data(50, seed=3)
    config = SurrogateConfig(update_policy="every_k", reoptimise_every=2)
    first = SurrogateUpdater(GPBank(DOMAIN, seed=4), policy_from_config(config))
    first.refresh(z[:30], y[:30])
    first.refresh(z[:34], y[:34])
    saved = first.state_dict()
    second = SurrogateUpdater(GPBank(DOMAIN, seed=4), policy_from_config(config))
    second.load_state(saved, z[:40], y[:40])
    first.refresh(z[:40], y[:40])
    second.refresh(z[:40], y[:40])
    assert first.last_reoptimised and second.last_reoptimised
    np.testing.assert_allclose(first.bank.theta, second.bank.theta, rtol=1e-9)
