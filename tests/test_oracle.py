"""The oracle bound's linearised look-ahead (altraj.bench.oracle) against scikit-learn
GPs refitted on one more point with the kernel fixed, and one oracle study."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

from altraj.bench.oracle import linearised_fantasy_error
from altraj.bench.robustness import DEFAULT_STRATEGIES, ORACLE, Task, make_tasks, run_task
from altraj.common.domain import N_Y
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.error_estimate import ErrorEstimate, Linearisation
from altraj.orchestrator.reference import cached_reference

NOISE = 1e-4


def _gp(x: np.ndarray, y: np.ndarray) -> GaussianProcessRegressor:
    kernel = ConstantKernel(2.0, "fixed") * RBF(0.4, "fixed")
    return GaussianProcessRegressor(kernel, alpha=NOISE, optimizer=None).fit(x, y)


def test_linearised_fantasy_error_is_the_refitted_gps_mean_through_the_sensitivities() -> None:
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, (12, 2))
    functions = [np.sin, np.cos, np.tanh, np.exp]
    y = np.column_stack([f(3 * x[:, 0] - x[:, 1]) for f in functions])
    nodes = np.column_stack([np.linspace(0, 1, 7), np.linspace(0.2, 0.8, 7)])
    candidates = rng.uniform(0, 1, (5, 2))
    y_candidates = np.column_stack([f(3 * candidates[:, 0] - candidates[:, 1]) for f in functions])
    n = len(nodes)
    gps = [_gp(x, y[:, j]) for j in range(N_Y)]
    points = np.vstack([nodes, candidates])
    moments = [gp.predict(points, return_cov=True) for gp in gps]
    cross = np.stack([cov[:n, n:] for _, cov in moments])
    variance = np.stack([np.diag(cov)[n:] for _, cov in moments])
    innovation = np.stack([y_candidates[:, j] - mean[n:] for j, (mean, _) in enumerate(moments)])
    rows = rng.normal(size=(2, n, n, N_Y))
    values = rng.uniform(1.0, 2.0, (n, 2))
    reference = values + rng.normal(scale=0.05, size=(n, 2))
    lin = Linearisation(
        np.arange(n, dtype=float), np.zeros((n, 5)), nodes, np.zeros(0), rows, values
    )
    estimate = ErrorEstimate(lin, np.zeros((N_Y, n, n)), np.zeros((2, n, n)))

    got = linearised_fantasy_error(
        estimate, reference, cross, variance, innovation, np.full(N_Y, NOISE)
    )

    for c in range(len(candidates)):
        moved = values - reference
        for j in range(N_Y):
            refit = _gp(np.vstack([x, candidates[c]]), np.append(y[:, j], y_candidates[c, j]))
            shift = refit.predict(nodes) - moments[j][0][:n]
            moved = moved + np.einsum("qik,k->iq", rows[:, :, :, j], shift)
        expected = 100 * np.max(np.mean(np.abs(moved) / np.abs(reference), axis=0))
        assert got[c] == pytest.approx(expected, rel=1e-6)


def test_oracle_study_adds_one_point_per_iteration_with_its_fantasy_error(
    tmp_path: Path,
) -> None:
    config = StudyConfig()
    reference = cached_reference(config, tmp_path)
    result = run_task(Task(ORACLE, 0, 22, (20, 22)), config.model_dump_json(), reference)
    assert [p["calls"] for p in result["curve"]] == [20, 21, 22]
    assert "fantasy_pct" not in result["curve"][0]
    assert all(np.isfinite(p["fantasy_pct"]) and p["fantasy_pct"] >= 0 for p in result["curve"][1:])


def test_make_tasks_runs_held_out_seeds_and_the_oracle_only_when_asked() -> None:
    tasks = make_tasks(2, 30, [20, 30, 40], ["gp", ORACLE], False, first_seed=10)
    assert [(t.strategy, t.seed) for t in tasks] == [
        (ORACLE, 10),
        (ORACLE, 11),
        ("gp", 10),
        ("gp", 11),
    ]
    assert all(t.checkpoints == (20, 30) for t in tasks)
    assert ORACLE not in DEFAULT_STRATEGIES
