"""The trajectory band: quantiles of sample trajectories, its shrinking with data on
the trajectory, the band stop rules, and the band in the study loop and its store."""

from __future__ import annotations

import math

import numpy as np
import pytest

from altraj.common.domain import N_Z
from altraj.orchestrator.config import ConfigError, StopConfig, parse_config
from altraj.orchestrator.core.band import (
    BAND_VARIABLES,
    DEFAULT_SAMPLES,
    N_STORED,
    band_from_trajectories,
    band_samples,
    trajectory_band,
)
from altraj.orchestrator.core.doe import adapted_lhs
from altraj.orchestrator.core.dynamics import R_EARTH_M
from altraj.orchestrator.core.gp import GPBank
from altraj.orchestrator.core.stop_rules import LoopState, decide, make_stop_rule
from altraj.orchestrator.core.stopping import StagnationMonitor
from altraj.orchestrator.core.trajectory import Trajectory, integrate_trajectory
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.store import StudyStore, load_study
from altraj.orchestrator.study import Study, new_record
from altraj.worker.models.representative import evaluate_point

SHORT = {"integrator": {"t_final_s": 40.0}}


def synthetic(t_end: float, altitude_m: float, n: int = 11) -> Trajectory:
    """A straight-line trajectory at constant altitude (Mach 6) ending at t_end."""
    t = np.linspace(0.0, t_end, n)
    states = np.zeros((n, 5))
    states[:, 0] = R_EARTH_M + altitude_m
    states[:, 1] = 1800.0
    states[:, 4] = 1800.0 * t
    z = np.tile([altitude_m, 6.0, 3.0, 4.0, 0.02, 500.0], (n, 1))
    return Trajectory(t, states, z, "final_time", "", 0, 0)


def test_band_quantiles_hold_early_ends_and_measure_relative_width():
    altitudes = np.arange(20_000.0, 30_001.0, 500.0)  # 21 trajectories
    trajs = [synthetic(100.0, h) for h in altitudes]
    trajs[0] = synthetic(50.0, altitudes[0])  # ends early: held beyond t = 50 s
    band = band_from_trajectories(trajs, np.linspace(0.0, 100.0, 5), (0.05, 0.95))
    assert band.lo.shape == band.hi.shape == (5, len(BAND_VARIABLES)) and band.n_samples == 21
    np.testing.assert_allclose(band.lo[:, 0], np.quantile(altitudes, 0.05))
    np.testing.assert_allclose(band.hi[:, 0], np.quantile(altitudes, 0.95))
    np.testing.assert_allclose(band.median[:, 0], 25_000.0)
    np.testing.assert_allclose(band.lo[:, 1], 6.0)  # Mach identical: zero width
    assert band.relative_width == pytest.approx((29_500.0 - 20_500.0) / 25_000.0)
    # the held trajectory moves the downrange band after t = 50 s only
    assert band.lo[-1, 6] == pytest.approx(np.quantile([1800.0 * 50] + [1800.0 * 100] * 20, 0.05))
    inside = band.contains(np.column_stack([np.full(5, 25_000.0), np.full(5, 6.0)]))
    assert inside.all()
    assert not band.contains(np.column_stack([np.full(5, 30_000.0), np.full(5, 6.0)]))[:, 0].any()
    with pytest.raises(ValueError, match="at least 2"):
        band_from_trajectories(trajs[:1], band.t)
    with pytest.raises(ValueError, match="quantiles"):
        band_from_trajectories(trajs, band.t, (0.9, 0.1))


def test_band_shrinks_when_points_are_added_along_the_trajectory():
    """Fit on the DoE, fly the band; add exact points on the mean trajectory, condition
    (same hyperparameters), fly again: the band narrows."""
    cfg = parse_config(SHORT)
    domain = cfg.domain.to_domain()
    Z = adapted_lhs(20, cfg.prior, domain, 1)
    Y = np.array([evaluate_point(z) for z in Z])
    bank = GPBank(domain, cfg.surrogate, seed=1)
    bank.fit(Z, Y)
    grid = np.linspace(0.0, cfg.integrator.t_final_s, 101)
    before = trajectory_band(cfg, bank, 12, grid, seed=4)
    mean = integrate_trajectory(cfg, bank)
    on_path = mean.z[np.linspace(0, len(mean.t) - 1, 8).astype(int)]
    Z2 = np.vstack([Z, on_path])
    bank.condition(Z2, np.array([evaluate_point(z) for z in Z2]))
    after = trajectory_band(cfg, bank, 12, grid, seed=4)
    assert after.relative_width < 0.5 * before.relative_width
    widths = lambda b: (b.hi - b.lo)[:, :2].mean(axis=0)  # noqa: E731
    assert np.all(widths(after) < widths(before))


def stagnated_monitor(stopped: bool) -> StagnationMonitor:
    monitor = StagnationMonitor(tolerance=1e-3, window=1, patience=2)
    values = np.ones((5, 2))
    for _ in range(3 if stopped else 1):
        monitor.update(values)
    assert monitor.stopped is stopped
    return monitor


@pytest.mark.parametrize(
    ("rule", "width", "stagnated", "reason"),
    [
        ("band", 5e-4, False, "band"),
        ("band", 2e-3, True, None),
        ("band", None, True, None),
        ("band+stagnation", 5e-4, False, None),
        ("band+stagnation", 5e-4, True, "band+stagnation"),
        ("band+stagnation", 2e-3, True, None),
        ("stagnation", 5e-4, False, None),
        ("stagnation", 2e-3, True, "stagnation"),
        ("budget", 5e-4, True, None),
    ],
)
def test_band_stop_rules(rule, width, stagnated, reason):
    config = StopConfig(rule=rule, band_tolerance=1e-3, budget=100)
    state = LoopState(stagnated_monitor(stagnated), 50, width)
    decision = decide(make_stop_rule(config), state, config)
    assert decision.reason == reason
    if reason and "band" in reason:
        assert "below tolerance" in decision.message


def test_budget_still_stops_a_band_rule_and_samples_default():
    config = StopConfig(rule="band", budget=40)
    state = LoopState(stagnated_monitor(False), 40, 1.0)
    assert decide(make_stop_rule(config), state, config).reason == "budget"
    assert band_samples(config) == DEFAULT_SAMPLES
    assert band_samples(StopConfig()) == 0
    assert band_samples(StopConfig(band_samples=8)) == 8


@pytest.mark.parametrize(
    ("stop", "field"),
    [({"band_quantiles": [0.9, 0.1]}, "band_quantiles"), ({"band_samples": 1}, "band_samples")],
)
def test_bad_band_settings_name_the_field(stop, field):
    with pytest.raises(ConfigError, match=field):
        parse_config({"stop": stop})


def test_study_with_the_band_rule_stores_and_publishes_the_band(tmp_path):
    cfg = parse_config(
        SHORT | {"stop": {"rule": "band", "band_tolerance": 0.5, "band_samples": 6, "budget": 40}}
    )
    events = []
    store = StudyStore.create(tmp_path / "s.h5", new_record(cfg))
    study = Study(cfg, LocalEvaluator(evaluate_point), store=store, on_progress=events.append)
    summary = study.run()
    assert summary.stop_reason == "band" and summary.iterations == 1  # loose tolerance
    widths = [e["band_width"] for e in events if e["event"] == "iteration"]
    assert widths and all(0.0 < w < 0.5 for w in widths)
    it = load_study(tmp_path / "s.h5").iterations[-1].trajectory
    assert it.band_lo.shape == it.band_hi.shape == (len(it.t), N_STORED)
    assert np.all(it.band_lo <= it.band_hi)
    assert it.attrs["band_samples"] == 6 and math.isclose(it.attrs["band_width"], widths[-1])
    assert it.z.shape[1] == N_Z
