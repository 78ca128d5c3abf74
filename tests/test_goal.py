"""Goal-oriented infill picks the point of largest estimated error reduction: on a
constructed case against brute-force conditioning, where the variance criterion of the
paper picks another point; and the strategy runs in a study, sync and async."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.config import parse_config
from altraj.orchestrator.core.error_estimate import ErrorEstimate, Linearisation, estimate_error
from altraj.orchestrator.core.goal import condition_on, error_reduction, goal_selection
from altraj.orchestrator.core.infill import _near
from altraj.orchestrator.core.strategies import GoalInfill, InfillContext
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


def on_nodes(cov: np.ndarray) -> np.ndarray:
    """The joint covariance of nodes and candidates when the candidates are the nodes."""
    return np.concatenate([np.concatenate([cov, cov], axis=2)] * 2, axis=1)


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
    cov = estimate.output_covariance
    assert np.allclose(error_reduction(estimate, cov, np.einsum("jii->ji", cov), noise), gains)
    chosen = goal_selection(estimate, on_nodes(cov), np.ones(N, bool), 1, noise)
    assert chosen == [int(np.argmax(gains))]
    assert chosen[0] != int(np.argmax(variance.max(axis=0)))  # where GP infill would go
    eligible = np.ones(N, bool)
    eligible[chosen] = False
    assert goal_selection(estimate, on_nodes(cov), eligible, 1, noise)[0] != chosen[0]


def test_greedy_batch_conditions_on_pending_and_on_its_own_picks():
    estimate, _ = constructed()
    noise = np.full(4, 1e-12)
    cov = estimate.output_covariance
    batch = goal_selection(estimate, on_nodes(cov), np.ones(N, bool), 3, noise)
    assert len(set(batch)) == 3 and {3, 4, 5} & set(batch)
    # a pending point at node 3 (joint covariance with itself): conditioned on it first
    joint = np.zeros((4, N + 1, N + 1))
    joint[:, :N, :N] = cov
    joint[:, :N, N] = cov[:, :, 3]
    joint[:, N, :N] = cov[:, 3, :]
    joint[:, N, N] = cov[:, 3, 3]
    conditioned = condition_on(joint, N, noise)
    assert np.allclose(conditioned, brute_force_conditioned(cov, 3, noise), atol=1e-12)
    assert 3 not in goal_selection(estimate, on_nodes(conditioned), np.ones(N, bool), 1, noise)


def test_a_candidate_between_nodes_is_scored_through_its_covariance_with_them():
    """The candidates need not be nodes: observing a point between two nodes reduces J
    by exactly what conditioning the nodes' covariance on it does (brute force)."""
    estimate, variance = constructed()
    noise = np.full(4, 1e-12)
    grid = np.concatenate([estimate.t, [3.0, 7.0]])  # the nodes, then two candidates
    corr = np.exp(-0.5 * ((grid[:, None] - grid[None, :]) / 1.5) ** 2)  # constructed()'s
    sd = np.sqrt(np.concatenate([variance, variance[:, [1, 3]]], axis=1))  # (4, N + 2)
    joint = np.einsum("ja,jb,ab->jab", sd, sd, corr) + 1e-12 * np.eye(N + 2)
    assert np.allclose(joint[:, :N, :N], estimate.output_covariance)
    base = objective(estimate, joint[:, :N, :N])
    gains = [
        base - objective(estimate, brute_force_conditioned(joint, c, noise)[:, :N, :N])
        for c in (N, N + 1)
    ]
    cross, var = joint[:, :N, N:], np.einsum("jcc->jc", joint[:, N:, N:])
    assert np.allclose(error_reduction(estimate, cross, var, noise), gains)
    assert gains[1] > gains[0]  # 7 s sits between the sensitive nodes, 3 s near CD's peak
    assert goal_selection(estimate, joint, np.ones(2, bool), 1, noise) == [1]
    # conditioning on the first pick lowers the second's gain: the batch is greedy
    assert goal_selection(estimate, joint, np.ones(2, bool), 2, noise, min_share=0.0)[0] == 1


def test_goal_skips_exact_repeats_only_not_the_length_scale_radius():
    """dJ measures what a point next to a known one adds: goal keeps such candidates
    (the loop's radius would drop them) and drops only exact repeats."""
    config = parse_config({"infill": {"strategy": "goal"}})
    domain = config.domain.to_domain()
    known = np.array(domain.lower) + 0.5 * (np.array(domain.upper) - np.array(domain.lower))
    width = np.array(domain.upper) - np.array(domain.lower)
    candidates = np.vstack([known, known + 0.01 * width, known + 0.3 * width])
    context = InfillContext(
        candidates=candidates,
        variance=np.ones((3, 4)),
        done=known[None],
        pending=np.empty((0, 6)),
        domain=domain,
        bank=None,  # type: ignore[arg-type]  # the eligibility test does not use it
        iteration=0,
        extra={},
        dedup_tol=np.full(6, 0.05),  # the loop's radius: candidate 1 is inside it
    )
    assert _near(domain.to_unit(candidates[1:2]), domain.to_unit(known[None]), 0.05)[0]
    eligible = GoalInfill(config)._eligible(context)
    assert eligible.tolist() == [False, True, True]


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
