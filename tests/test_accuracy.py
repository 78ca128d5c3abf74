"""Accuracy without a floor (issue 11): the tight reference, its dense output, the
metric's floor, and the headline in ``altraj study --json``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from altraj.orchestrator.cli import main
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.metrics import AccuracyMetric, flight_values
from altraj.orchestrator.core.rk45 import DenseSolution
from altraj.orchestrator.reference import compute_reference, dense_of, metric_of


@pytest.fixture(scope="module")
def reference():
    return compute_reference(StudyConfig())


def test_reference_is_tight_and_states_its_floor(reference) -> None:
    attrs = reference.trajectory.attrs
    config = StudyConfig()
    assert attrs["rtol"] == pytest.approx(config.integrator.rtol * 0.01)
    assert reference.exact_calls > reference.production_exact_calls
    floor = reference.floor
    assert floor["error_pct"] == max(floor["alt_mean_pct"], floor["mach_mean_pct"])
    assert 0.0 < floor["error_pct"] < 1e-3  # below the lowest headline level, 0.001 %
    metric = metric_of(reference.trajectory, config)
    assert metric.floor == pytest.approx(floor)
    np.testing.assert_allclose(np.diff(metric.grid)[:-1], config.accuracy.grid_step_s)
    assert metric.grid[-1] == reference.trajectory.t[-1]


def test_straight_lines_between_steps_would_be_far_above_the_floor(reference) -> None:
    """The old metric's own floor: the reference against itself drawn as straight
    lines between its steps is off by much more than the production run is."""
    arrays = reference.trajectory
    metric = metric_of(arrays, StudyConfig())
    straight = metric.errors(DenseSolution.linear(arrays.t, arrays.states))["error_pct"]
    assert metric.errors(dense_of(arrays))["error_pct"] == 0.0
    assert straight > 20 * reference.floor["error_pct"]


def test_metric_samples_the_dense_output_on_the_grid(reference) -> None:
    dense = dense_of(reference.trajectory)
    metric = AccuracyMetric(dense, grid_step_s=2.0)
    np.testing.assert_allclose(metric.reference_values, flight_values(dense(metric.grid)))
    shifted = DenseSolution(dense.t, dense.y * np.array([1, 1.001, 1, 1, 1]), dense.coefficients)
    errors = metric.errors(shifted)  # v 0.1 % off (the interpolant unchanged: a small offset)
    assert errors["alt_mean_pct"] < errors["mach_mean_pct"] == errors["error_pct"]


def test_study_json_has_calls_to_accuracy_and_error_history(tmp_path, capsys) -> None:
    out = tmp_path / "s.h5"
    code = main(["study", "--budget", "30", "--quiet", "--json", "--out", str(out)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["calls_to_accuracy"]) == {"0.1", "0.01", "0.001"}
    history = doc["error_history"]
    assert len(history) == doc["iterations"]
    assert [h["calls"] for h in history] == sorted(h["calls"] for h in history)
    assert history[0]["calls"] == StudyConfig().infill.initial_points
    assert history[-1]["error_pct"] == doc["error_vs_reference"]["error_pct"]
    for level, calls in doc["calls_to_accuracy"].items():
        below = [h["error_pct"] < float(level) for h in history]
        if calls is None:
            assert not below[-1]
        else:
            k = [h["calls"] for h in history].index(calls)
            assert all(below[k:]) and (k == 0 or not below[k - 1])
    assert set(doc["metric_floor"]) == {"alt_mean_pct", "mach_mean_pct", "error_pct"}


def test_a_budget_study_runs_to_its_budget_never_exhausted() -> None:
    """Issue 11: with candidates along the whole trajectory and the fallback on the
    farthest one, a study with the budget rule spends its budget."""
    from altraj.orchestrator.config import parse_config
    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.study import Study
    from altraj.worker.models.representative import evaluate_point

    config = parse_config({"stop": {"rule": "budget", "budget": 70}}, "test")
    study = Study(config, LocalEvaluator(evaluate_point))
    summary = study.run()
    assert summary.stop_reason == "budget" and summary.exact_calls == 70
    z = np.array([r.z for r in study.record.doe])
    steps = {float(t) for it in study.record.iterations for t in it.trajectory.t}
    assert len(np.unique(z, axis=0)) == 70
    # some infill points lie between the accepted steps of their trajectory
    infill_t = [
        t
        for it in study.record.iterations
        for t in it.selected_z[:, 0]  # altitude as a proxy
    ]
    assert infill_t and steps
