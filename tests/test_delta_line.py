"""The providers along the elevator axis (the trim's view): a GP bank's own line gives
its row paths' values bit for bit, and a trajectory on it is the one flown row by row."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.common.domain import IDX_DELTA, N_Z
from altraj.orchestrator.config import DomainConfig, SurrogateConfig, parse_config
from altraj.orchestrator.core.aero import CountingProvider, FunctionProvider, delta_line
from altraj.orchestrator.core.doe import adapted_lhs
from altraj.orchestrator.core.gp import GPBank
from altraj.orchestrator.core.kernels import KERNELS
from altraj.orchestrator.core.trajectory import integrate_trajectory
from altraj.worker.models.representative import evaluate_point

DOMAIN = DomainConfig().to_domain()


def smooth_outputs(u: np.ndarray) -> np.ndarray:
    return np.column_stack(
        [
            np.sin(3 * u[:, 0]) + u[:, 3] ** 2,
            np.cos(2 * u[:, 2] * u[:, 3]) + u[:, 0],
            0.01 * (u[:, 4] - u[:, 3] ** 3 + 0.1 * u[:, 0]),
            40.0 + 10.0 * np.exp(u[:, 1]) + u[:, 3],
        ]
    )


def fitted_bank(kernel: str, n: int = 40) -> GPBank:
    u = np.random.default_rng(3).uniform(size=(n, N_Z))
    bank = GPBank(DOMAIN, SurrogateConfig(kernel=kernel), seed=2)
    bank.fit(DOMAIN.from_unit(u), smooth_outputs(u))
    return bank


class RowByRow:
    """The bank behind a plain provider (no ``along_delta``): every trim call a fresh row."""

    def __init__(self, bank: GPBank) -> None:
        self.bank = bank

    def evaluate(self, z: np.ndarray) -> np.ndarray:
        return self.bank.evaluate(z)

    def pitching_moment(self, z: np.ndarray) -> np.ndarray:
        return self.bank.pitching_moment(z)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_the_bank_line_gives_the_row_paths_values_bit_for_bit(kernel: str) -> None:
    bank = fitted_bank(kernel)
    z = DOMAIN.from_unit(np.random.default_rng(5).uniform(size=(1, N_Z)))
    line = bank.along_delta(z.copy())
    # the same delta twice, back to an earlier one, and the row's own delta last
    for delta in (-3.0, 1.25, 1.25, 7.5, -3.0, float(z[0, IDX_DELTA])):
        row = z.copy()
        row[0, IDX_DELTA] = delta
        np.testing.assert_array_equal(line.pitching_moment(delta), bank.pitching_moment(row)[0])
        np.testing.assert_array_equal(line.evaluate(delta), bank.mean_row(row))


def test_a_plain_provider_line_sets_the_row_and_counts_each_call() -> None:
    seen = []

    def model(z: np.ndarray) -> np.ndarray:
        seen.append(z[0, IDX_DELTA])
        return np.tile([0.1, 0.2, z[0, IDX_DELTA] - 1.0, 30.0], (len(z), 1))

    counting = CountingProvider(FunctionProvider(model))
    z = np.zeros((1, N_Z))
    line = delta_line(counting, z)
    assert line.pitching_moment(3.0) == 2.0
    np.testing.assert_array_equal(line.evaluate(0.5), [0.1, 0.2, -0.5, 30.0])
    assert seen == [3.0, 0.5]
    assert z[0, IDX_DELTA] == 0.5
    assert counting.calls == 2


def test_a_surrogate_trajectory_is_the_one_flown_row_by_row() -> None:
    """The line (distances kept per trim) changes no bit of the
    trajectory nor its call count against a provider called a fresh row at a time."""
    cfg = parse_config({"integrator": {"t_final_s": 40.0}})
    domain = cfg.domain.to_domain()
    Z = adapted_lhs(24, cfg.prior, domain, 1)
    bank = GPBank(domain, cfg.surrogate, seed=1)
    bank.fit(Z, np.array([evaluate_point(z) for z in Z]))
    fast = integrate_trajectory(cfg, bank)
    plain = integrate_trajectory(cfg, RowByRow(bank))
    assert fast.status == plain.status == "final_time"
    np.testing.assert_array_equal(fast.t, plain.t)
    np.testing.assert_array_equal(fast.states, plain.states)
    np.testing.assert_array_equal(fast.z, plain.z)
    assert (fast.rhs_evaluations, fast.aero_calls) == (plain.rhs_evaluations, plain.aero_calls)


def test_the_studys_cancellable_surrogate_keeps_the_bank_line_and_its_stop_check() -> None:
    import threading

    from altraj.orchestrator.study import Cancelled, _CancellableProvider

    bank = fitted_bank("matern52", n=12)
    z = DOMAIN.from_unit(np.full((1, N_Z), 0.5))
    stop = threading.Event()
    line = delta_line(CountingProvider(_CancellableProvider(bank, stop)), z)
    np.testing.assert_array_equal(line.evaluate(2.0), bank.along_delta(z).evaluate(2.0))
    assert type(line.line) is type(bank.along_delta(z))  # the bank's own, not row by row
    stop.set()
    with pytest.raises(Cancelled):
        delta_line(_CancellableProvider(bank, stop), z)
