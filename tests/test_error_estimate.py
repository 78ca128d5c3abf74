"""The linearised trajectory error estimate: its sensitivities against finite
differences of the full trajectory on the exact model (Cm through the trim included),
and its covariance algebra against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.config import parse_config
from altraj.orchestrator.core.aero import FunctionProvider
from altraj.orchestrator.core.error_estimate import estimate_error, linearise
from altraj.orchestrator.core.trajectory import integrate_trajectory
from altraj.worker.models.representative import evaluate_point

TIGHT = {"rtol": 1e-10, "atol": [1e-6, 1e-8, 1e-12, 1e-8, 1e-5], "trim_tol_deg": 1e-11}
SCALE = np.array([0.02, 0.1, 0.01, 10.0])


def exact(z: np.ndarray) -> np.ndarray:
    return np.array([evaluate_point(row) for row in np.atleast_2d(z)])


def bump(z: np.ndarray) -> np.ndarray:
    """A smooth output error (n, 4) of every output, ~1e-3 of each output's size."""
    z = np.atleast_2d(z)
    h, mach = z[:, 0], z[:, 1]
    return np.column_stack(
        [
            1e-4 * (1 + 0.5 * np.sin(h / 4000)),
            5e-4 * np.cos(mach),
            2e-5 * (1 + np.sin(2 * mach)),
            1e-2 * (1 + 0.3 * np.cos(h / 3000)),
        ]
    )


@pytest.fixture(scope="module")
def case():
    config = parse_config({"integrator": TIGHT})
    base = integrate_trajectory(config, FunctionProvider(exact))
    return config, base, linearise(config, FunctionProvider(exact), base, SCALE)


@pytest.mark.parametrize("outputs", [(0, 1, 2, 3), (2,)])
def test_sensitivities_match_finite_differences_of_the_full_trajectory(case, outputs):
    """Perturb the exact model by eta * bump (all outputs, or Cm alone: the trim path)
    and compare the change of the integrated states at the control-table corners and
    the final time (both integrations step exactly onto them) with S e."""
    config, base, lin = case
    mask = np.zeros(4)
    mask[list(outputs)] = 1.0
    eta = 0.5
    perturbed = integrate_trajectory(
        config, FunctionProvider(lambda z: exact(z) + eta * mask * bump(z))
    )
    predicted = eta * np.einsum("iakj,kj->ia", lin.sensitivity, mask * bump(lin.z))
    times = [30.0, 60.0, 90.0, 120.0]
    fd = np.array([perturbed.states[np.argmin(abs(perturbed.t - t))] for t in times])
    fd -= np.array([base.states[np.argmin(abs(base.t - t))] for t in times])
    lin_at = predicted[[int(np.argmin(abs(lin.t - t))) for t in times]]
    size = np.abs(fd[:, :4]).max(axis=0)  # r, v, gamma, m (downrange is their integral)
    assert np.all(size > 0)
    assert np.all(np.abs(lin_at[:, :4] - fd[:, :4]) <= 0.08 * size)


def test_covariance_of_the_estimate_matches_monte_carlo(case):
    """Cov(dq) = R C R^T: against the sample covariance of R e for e ~ N(0, C)."""
    _, _, lin = case
    n = len(lin.t)
    rng = np.random.default_rng(0)
    t = lin.t
    C = np.stack([s**2 * np.exp(-0.5 * ((t[:, None] - t[None, :]) / 15.0) ** 2) for s in SCALE])
    C *= 1e-6
    C += 1e-18 * np.eye(n)
    estimate = estimate_error(lin, C)
    draws = np.stack([np.linalg.cholesky(C[j]) @ rng.standard_normal((n, 4000)) for j in range(4)])
    dh = np.einsum("ikj,jkd->id", lin.rows[0], draws)
    assert np.allclose(dh.std(axis=1), estimate.sd[:, 0], rtol=0.08, atol=1e-9 * estimate.sd.max())
    pct = estimate.mean_error_pct(0.5, draws=4000)
    assert pct.shape == (2,) and np.all(pct > 0)


def test_error_rule_stops_when_the_estimated_error_quantile_is_below_tolerance(case):
    from altraj.orchestrator.config import StopConfig
    from altraj.orchestrator.core.stop_rules import LoopState, decide, make_stop_rule
    from altraj.orchestrator.core.stopping import StagnationMonitor

    _, _, lin = case
    n = len(lin.t)
    config = StopConfig(rule="error", error_tolerance=0.01, error_confidence=0.9, budget=99)
    rule = make_stop_rule(config)
    assert rule.needs_error_estimate
    monitor = StagnationMonitor.from_config(config)
    shape = np.stack([np.eye(n) * s**2 for s in SCALE])
    for factor, stops in ((1e-12, True), (1e-4, False)):
        estimate = estimate_error(lin, factor * shape)
        pct = estimate.mean_error_pct(0.9)
        assert bool(max(pct) < 0.01) is stops, pct
        decision = decide(rule, LoopState(monitor, 30, None, estimate), config)
        assert (decision.reason == "error") is stops
    assert not decide(rule, LoopState(monitor, 30, None, None), config).stop


def test_error_quantile_equals_the_double_precision_monte_carlo(case):
    """mean_error_pct (cached single-precision normals) against the same draws of
    default_rng(seed) in double precision, sample by sample: equal to rounding."""
    _, _, lin = case
    n = len(lin.t)
    t = lin.t
    C = np.stack([s**2 * np.exp(-0.5 * ((t[:, None] - t[None, :]) / 20.0) ** 2) for s in SCALE])
    estimate = estimate_error(lin, 1e-6 * C + 1e-18 * np.eye(n))
    rng = np.random.default_rng(3)
    expected = []
    for q in range(2):
        w, V = np.linalg.eigh(estimate.covariance[q])
        dq = rng.standard_normal((500, n)) @ (V * np.sqrt(np.maximum(w, 0.0))).T
        error = np.mean(np.abs(dq) / np.abs(estimate.values[:, q]), axis=1)
        expected.append(100.0 * np.quantile(error, 0.9))
    assert np.allclose(estimate.mean_error_pct(0.9, draws=500, seed=3), expected, rtol=1e-5)
    # twice the covariance exactly (a power of two scales without rounding), so the
    # same draws scale by sqrt(2): 2e-6 C + 1e-18 I would move the near-zero
    # eigenvalues by rounding, which depends on the BLAS thread count
    again = estimate_error(lin, 2.0 * (1e-6 * C + 1e-18 * np.eye(n))).mean_error_pct(0.9, 500, 3)
    assert np.allclose(again, np.sqrt(2.0) * np.array(expected), rtol=1e-4)  # same draws
