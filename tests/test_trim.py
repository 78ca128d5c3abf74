"""Elevator trim on toy pitching-moment laws with known roots."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from altraj.common.domain import IDX_ALPHA, IDX_CM, IDX_DELTA
from altraj.orchestrator.core.aero import CountingProvider, FunctionProvider
from altraj.orchestrator.core.trim import ElevatorTrim, TrimError, TrimState

TOL = 1e-7
RANGE = (-20.0, 20.0)


def provider(cm):
    """Cm = cm(alpha, delta); the other outputs are recognisable functions of z."""

    def f(z):
        alpha, delta = z[:, IDX_ALPHA], z[:, IDX_DELTA]
        return np.column_stack([0.01 + 0 * alpha, 0.02 * alpha, cm(alpha, delta), 10 + delta])

    return CountingProvider(FunctionProvider(f))


def row(alpha):
    return np.array([[25_000.0, 6.0, alpha, 0.0, 0.02, 50.0]])


def linear(alpha, delta):
    return 0.004 * (alpha - 2.0) - 0.002 * delta


def nonlinear(alpha, delta):
    """Monotone in delta but curved, as an elevator's effectiveness saturates."""
    return 0.004 * (alpha - 2.0) - 0.03 * np.tanh(delta / 15.0) - 1e-5 * delta**2


def root(cm, alpha):
    return brentq(lambda d: float(cm(np.array([alpha]), np.array([d]))[0]), *RANGE, xtol=1e-14)


@pytest.mark.parametrize("cm", [linear, nonlinear])
def test_cold_start_finds_the_root_and_returns_outputs_there(cm):
    prov = provider(cm)
    state = TrimState()
    z = row(5.0)
    y = ElevatorTrim(prov, RANGE, TOL).solve(0.0, z, state)
    delta = z[0, IDX_DELTA]
    assert delta == pytest.approx(root(cm, 5.0), abs=TOL)
    assert state.delta_deg == delta
    assert y[3] == 10 + delta  # the outputs are those at the trimmed delta
    assert abs(y[IDX_CM]) < 1e-9
    assert prov.calls == state.evaluations and state.solves == 1
    slope = (cm(5.0, delta + 1e-4) - cm(5.0, delta - 1e-4)) / 2e-4
    assert state.slope_per_deg == pytest.approx(slope, rel=1e-3)


@pytest.mark.parametrize("cm", [linear, nonlinear])
def test_warm_started_sequence_needs_about_three_calls(cm):
    """A slowly varying flight condition, as along a trajectory."""
    prov = provider(cm)
    state = TrimState()
    trim = ElevatorTrim(prov, RANGE, TOL)
    alphas = 4.0 + 2.0 * np.sin(np.linspace(0.0, 3.0, 200))
    trim.solve(0.0, row(alphas[0]), state)
    calls_before = prov.calls
    for k, alpha in enumerate(alphas[1:], start=1):
        z = row(alpha)
        trim.solve(float(k), z, state)
        assert z[0, IDX_DELTA] == pytest.approx(root(cm, alpha), abs=2 * TOL)
    per_trim = (prov.calls - calls_before) / (len(alphas) - 1)
    assert per_trim <= 3.2
    assert prov.calls == state.evaluations


def test_converged_warm_start_costs_two_calls_at_most():
    prov = provider(linear)
    state = TrimState()
    trim = ElevatorTrim(prov, RANGE, TOL)
    trim.solve(0.0, row(3.0), state)
    before = prov.calls
    trim.solve(1.0, row(3.0), state)
    assert prov.calls - before <= 2


def test_no_sign_change_raises_a_clear_error():
    prov = provider(lambda alpha, delta: 0.05 + 0.001 * delta)  # > 0 on all of [-20, 20]
    with pytest.raises(TrimError) as info:
        ElevatorTrim(prov, RANGE, TOL).solve(12.5, row(7.0), TrimState())
    err = info.value
    text = str(err)
    assert text.startswith("no trim in delta [-20, 20] deg at t=12.5 s, h=25000 m, M=6,")
    assert "alpha=7 deg" in text and "Cm(-20)=0.03" in text and "Cm(20)=0.07" in text
    assert err.cm_ends == pytest.approx((0.03, 0.07))
    assert err.t == 12.5 and err.z[IDX_ALPHA] == 7.0


def test_warm_state_that_no_longer_trims_raises_too():
    """A warm start must not hide a lost trim: the range ends are checked."""
    state = TrimState()
    trim = ElevatorTrim(provider(linear), RANGE, TOL)
    trim.solve(0.0, row(3.0), state)
    with pytest.raises(TrimError):
        trim.solve(1.0, row(40.0), state)  # root at delta = 76 deg


def test_bad_warm_start_falls_back_and_converges():
    """A stale delta and a slope of the wrong sign: secant steps leave the range,
    the bracketed fallback still finds the root."""
    prov = provider(nonlinear)
    state = TrimState(delta_deg=19.0, slope_per_deg=+0.5)
    z = row(6.0)
    ElevatorTrim(prov, RANGE, TOL).solve(0.0, z, state)
    assert z[0, IDX_DELTA] == pytest.approx(root(nonlinear, 6.0), abs=TOL)
    assert state.slope_per_deg < 0


def test_root_near_a_bound():
    cm = lambda alpha, delta: 0.001 * (19.999 - delta)  # noqa: E731
    z = row(0.0)
    ElevatorTrim(provider(cm), RANGE, TOL).solve(0.0, z, TrimState())
    assert z[0, IDX_DELTA] == pytest.approx(19.999, abs=TOL)


def test_warm_start_follows_its_own_root_when_there_are_two():
    """Cm = (delta - 5)(delta + 5): started near -5 the trim stays there."""
    cm = lambda alpha, delta: 1e-3 * (delta - 5.0) * (delta + 5.0) + 0 * alpha  # noqa: E731
    state = TrimState(delta_deg=-4.0, slope_per_deg=-0.008)
    z = row(0.0)
    ElevatorTrim(provider(cm), RANGE, TOL).solve(0.0, z, state)
    assert z[0, IDX_DELTA] == pytest.approx(-5.0, abs=TOL)


def test_only_rows_in_range_are_asked_for():
    seen = []

    def cm(alpha, delta):
        seen.extend(delta.tolist())
        return nonlinear(alpha, delta)

    state = TrimState(delta_deg=-19.5, slope_per_deg=-1e-4)  # first Newton step far outside
    ElevatorTrim(provider(cm), RANGE, TOL).solve(0.0, row(9.0), state)
    assert all(RANGE[0] <= d <= RANGE[1] for d in seen)
    assert all(math.isfinite(d) for d in seen)


@pytest.mark.parametrize("cm", [linear, nonlinear])
def test_rows_are_trimmed_together_to_the_scalar_roots(cm):
    """solve_rows: every row at its root to the tolerance; a row whose Newton step
    leaves the range from its guess (the nonlinear law's flat end) or whose guess is
    NaN falls back on the one-row solve and still ends at its root."""
    alphas = np.array([0.0, 2.0, 5.0, 8.0, 5.0])
    z = np.vstack([row(a) for a in alphas])
    z[:, IDX_DELTA] = [1.0, -3.0, 19.9, np.nan, -19.9]
    ElevatorTrim(provider(cm), RANGE, TOL).solve_rows(np.zeros(len(z)), z, 1e-5)
    expected = [root(cm, a) for a in alphas]
    assert np.allclose(z[:, IDX_DELTA], expected, rtol=0.0, atol=10 * TOL)
