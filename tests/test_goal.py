"""Goal-oriented infill picks the point of largest estimated error reduction: on a
constructed case against brute-force conditioning, where the variance criterion of the
paper picks another point; and the strategy runs in a study, sync and async."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.config import parse_config
from altraj.orchestrator.core.error_estimate import ErrorEstimate, Linearisation, estimate_error
from altraj.orchestrator.core.goal import condition_on, error_reduction, goal_selection
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.study import Study
from altraj.worker.models.representative import evaluate_point

N = 6


def constructed() -> tuple[ErrorEstimate, np.ndarray]:
    """Six nodes. The largest output variance (CD at node 1) does not affect the
    trajectory; the trajectory is sensitive to CL at nodes 3-4 and Cm at node 5."""
    t = np.linspace(0.0, 10.0, N)
    rows = np.zeros((2, N, N, 4))
    rows[0, 3:, 3, 1] = 50.0  # h after node 3 depends on CL at node 3
    rows[0, 4:, 4, 1] = 20.0
    rows[1, 5:, 5, 2] = 3.0  # Mach at node 5 on Cm there
    variance = np.full((4, N), 1e-6)
    variance[0, 1] = 1.0  # the paper's criterion goes here
    tau = 1.5
    corr = np.exp(-0.5 * ((t[:, None] - t[None, :]) / tau) ** 2)
    cov = np.stack([np.sqrt(np.outer(v, v)) * corr for v in variance]) + 1e-12 * np.eye(N)
    lin = Linearisation(
        t=t,
        states=np.zeros((N, 5)),
        z=np.tile(np.arange(N, dtype=float)[:, None], (1, 6)),
        sensitivity=np.zeros((N, 5, N, 4)),
        rows=rows,
        values=np.column_stack([np.full(N, 30_000.0), np.full(N, 7.0)]),
    )
    return estimate_error(lin, cov), variance


def objective(estimate: ErrorEstimate, covariance: np.ndarray) -> float:
    """J of goal.py computed the long way: the covariance propagated, then its trace."""
    other = estimate_error(estimate.linearisation, covariance)
    return float(np.mean(np.einsum("qii->iq", other.covariance) / estimate.values**2) * 2)


def brute_force_conditioned(cov: np.ndarray, c: int, noise: np.ndarray) -> np.ndarray:
    out = cov.copy()
    for j in range(4):
        out[j] -= np.outer(cov[j][:, c], cov[j][c, :]) / (cov[j][c, c] + noise[j])
    return out


def test_goal_picks_the_largest_error_reduction_not_the_largest_variance():
    estimate, variance = constructed()
    noise = np.full(4, 1e-12)
    base = objective(estimate, estimate.output_covariance)
    gains = [
        base - objective(estimate, brute_force_conditioned(estimate.output_covariance, c, noise))
        for c in range(N)
    ]
    assert np.allclose(error_reduction(estimate, estimate.output_covariance, noise), gains)
    chosen = goal_selection(estimate, np.ones(N, bool), 1, noise)
    assert chosen == [int(np.argmax(gains))]
    assert chosen[0] != int(np.argmax(variance.max(axis=0)))  # where GP infill would go
    eligible = np.ones(N, bool)
    eligible[chosen] = False
    assert goal_selection(estimate, eligible, 1, noise)[0] != chosen[0]


def test_greedy_batch_conditions_on_pending_and_on_its_own_picks():
    estimate, _ = constructed()
    noise = np.full(4, 1e-12)
    batch = goal_selection(estimate, np.ones(N, bool), 3, noise)
    assert len(set(batch)) == 3 and {3, 4, 5} & set(batch)
    # a pending point at node 3 (joint covariance with itself): conditioned on it first
    joint = np.zeros((4, N + 1, N + 1))
    cov = estimate.output_covariance
    joint[:, :N, :N] = cov
    joint[:, :N, N] = cov[:, :, 3]
    joint[:, N, :N] = cov[:, 3, :]
    joint[:, N, N] = cov[:, 3, 3]
    conditioned = condition_on(joint, N, noise)
    assert np.allclose(conditioned, brute_force_conditioned(cov, 3, noise), atol=1e-12)
    assert 3 not in goal_selection(estimate, np.ones(N, bool), 1, noise, conditioned)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_goal_strategy_runs_a_study(mode):
    config = parse_config(
        {
            "infill": {"strategy": "goal", "mode": mode, "initial_points": 20},
            "stop": {"rule": "budget", "budget": 26},
            "surrogate": {"restarts": 0, "hyperparameter_draws": 8},
        }
    )
    study = Study(config, LocalEvaluator(evaluate_point))
    summary = study.run()
    assert summary.exact_calls == 26 and summary.stop_reason == "budget"
    assert "error_alt_pct" in study.record.iterations[-1].trajectory.attrs
