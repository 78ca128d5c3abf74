"""Our Dormand-Prince 5(4) against scipy's RK45 and against closed-form solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from altraj.orchestrator.core.rk45 import DormandPrince45, StepSizeTooSmall, integrate


def decay(t, y):
    return -0.7 * y


def oscillator(t, y):
    return np.array([y[1], -4.0 * y[0]])


def rational(t, y):
    """y' = -2 t y^2, y(0) = 1: y = 1 / (1 + t^2)."""
    return -2.0 * t * y**2


CASES = [
    # (f, y0, t_final, closed form y(t))
    (decay, [2.0], 10.0, lambda t: 2.0 * np.exp(-0.7 * t)[:, None]),
    (
        oscillator,
        [1.0, 0.0],
        15.0,
        lambda t: np.column_stack([np.cos(2 * t), -2 * np.sin(2 * t)]),
    ),
    (rational, [1.0], 20.0, lambda t: (1.0 / (1.0 + t**2))[:, None]),
]
SETTINGS = [  # (rtol, atol, max_step)
    (1e-3, 1e-6, math.inf),
    (1e-6, 1e-9, math.inf),
    (1e-9, 1e-12, 0.5),
    (1e-6, [1e-8, 1e-3], math.inf),
]


def no_aux(f):
    return lambda t, y: (np.asarray(f(t, y), dtype=float), None)


@pytest.mark.parametrize("f, y0, t_final, exact", CASES)
@pytest.mark.parametrize("rtol, atol, max_step", SETTINGS)
def test_same_steps_and_evaluations_as_scipy(f, y0, t_final, exact, rtol, atol, max_step):
    if isinstance(atol, list) and len(atol) != len(y0):
        atol = atol[: len(y0)]
    ref = solve_ivp(f, (0.0, t_final), y0, method="RK45", rtol=rtol, atol=atol, max_step=max_step)
    ours = integrate(no_aux(f), 0.0, y0, t_final, rtol=rtol, atol=atol, max_step=max_step)
    assert ref.status == 0 and ours.status == "finished"
    assert ours.t.shape == ref.t.shape
    np.testing.assert_allclose(ours.t, ref.t, rtol=1e-12, atol=0)
    assert ours.nfev == ref.nfev
    np.testing.assert_allclose(ours.y, ref.y.T, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("f, y0, t_final, exact", CASES)
@pytest.mark.parametrize("rtol", [1e-3, 1e-6, 1e-9])
def test_global_error_follows_the_tolerance(f, y0, t_final, exact, rtol):
    """Against the closed form, the global error stays within a few rtol of max |y|
    (the oscillator accumulates over its five periods, hence the factor 20)."""
    sol = integrate(no_aux(f), 0.0, y0, t_final, rtol=rtol, atol=1e-3 * rtol)
    error = np.max(np.abs(sol.y - exact(sol.t))) / np.max(np.abs(sol.y))
    assert error < 20 * rtol


def test_rejected_steps_counted_and_matching_scipy():
    """A stiff-ish start forces rejections; nfev still equals scipy's."""

    def f(t, y):
        return np.array([-50.0 * (y[0] - np.cos(t))])

    ref = solve_ivp(f, (0, 3), [0.0], method="RK45", rtol=1e-5, atol=1e-8)
    ours = integrate(no_aux(f), 0, [0.0], 3, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(ours.t, ref.t, rtol=1e-12)
    assert ours.nfev == ref.nfev
    assert ours.rejected > 0
    assert ours.nfev == 2 + 6 * (len(ours.t) - 1 + ours.rejected)


def test_dense_output_matches_scipy():
    ref = solve_ivp(oscillator, (0, 5), [1.0, 0.0], method="RK45", dense_output=True)
    stepper = DormandPrince45(no_aux(oscillator), 0, [1.0, 0.0], 5, rtol=1e-3, atol=1e-6)
    while stepper.t < 5:
        stepper.step()
        dense = stepper.dense_output()
        for x in (0.0, 0.3, 0.77, 1.0):
            t = stepper.t_old + x * (stepper.t - stepper.t_old)
            np.testing.assert_allclose(dense(t), ref.sol(t), rtol=1e-12, atol=1e-14)


def test_aux_is_the_last_stage_at_each_accepted_point():
    """With FSAL the aux kept at t_k is the one fun returned at exactly (t_k, y_k)."""

    def fun(t, y):
        return oscillator(t, y), (t, y.copy())

    sol = integrate(fun, 0.0, [1.0, 0.0], 6.0, rtol=1e-6, atol=1e-9)
    assert len(sol.aux) == len(sol.t)
    for t, y, (t_aux, y_aux) in zip(sol.t, sol.y, sol.aux, strict=True):
        assert t_aux == t
        np.testing.assert_array_equal(y_aux, y)


def test_guard_located_like_scipy_event_and_closed_form():
    """Decay y = 2 exp(-0.7 t) crosses 0.5 at t = ln 4 / 0.7."""

    def event(t, y):
        return y[0] - 0.5

    event.terminal, event.direction = True, -1
    ref = solve_ivp(decay, (0, 10), [2.0], method="RK45", rtol=1e-8, atol=1e-10, events=event)
    ours = integrate(
        no_aux(decay), 0, [2.0], 10, rtol=1e-8, atol=1e-10, guards=[lambda t, y: y[0] - 0.5]
    )
    assert ours.status == "event" and ours.event == 0
    t_star = math.log(4.0) / 0.7
    assert ours.t[-1] == pytest.approx(ref.t_events[0][0], rel=1e-12)
    assert ours.t[-1] == pytest.approx(t_star, rel=1e-7)
    assert ours.y[-1, 0] >= 0.5  # on the admissible side
    assert ours.y[-1, 0] == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_allclose(ours.t[:-1], ref.t[:-1], rtol=1e-12)
    assert ours.nfev == ref.nfev + 1  # fun evaluated once more at the crossing
    assert ours.aux[-1] is None


def test_earliest_of_several_guards_wins():
    guards = [lambda t, y: y[0] - 0.2, lambda t, y: 1.0 - t, lambda t, y: y[0] - 1.9]
    sol = integrate(no_aux(decay), 0, [2.0], 10, rtol=1e-6, atol=1e-9, max_step=5, guards=guards)
    assert sol.event == 2
    assert sol.t[-1] == pytest.approx(math.log(2.0 / 1.9) / 0.7, rel=1e-6)


def test_guard_failing_at_start_gives_one_point_and_no_call():
    calls = []

    def fun(t, y):
        calls.append(t)
        return decay(t, y), None

    sol = integrate(fun, 0, [2.0], 10, rtol=1e-6, atol=1e-9, guards=[lambda t, y: 1.0 - y[0]])
    assert sol.status == "event" and sol.event == 0
    assert sol.t.tolist() == [0.0] and sol.nfev == 0 and not calls


class Boom(Exception):
    pass


def test_caught_exception_ends_at_last_accepted_step():
    def fun(t, y):
        if t > 3.0:
            raise Boom(f"t = {t}")
        return decay(t, y), None

    sol = integrate(fun, 0, [2.0], 10, rtol=1e-6, atol=1e-9, catch=(Boom,))
    assert sol.status == "failed" and isinstance(sol.error, Boom)
    assert sol.t[-1] <= 3.0 and len(sol.t) == len(sol.y) == len(sol.aux)
    with pytest.raises(Boom):
        integrate(fun, 0, [2.0], 10, rtol=1e-6, atol=1e-9)


def test_exception_at_the_first_evaluation():
    def fun(t, y):
        raise Boom("never")

    sol = integrate(fun, 0, [2.0], 10, rtol=1e-6, atol=1e-9, catch=(Boom,))
    assert sol.status == "failed" and sol.t.tolist() == [0.0] and sol.aux == [None]


def test_blow_up_fails_like_scipy():
    """y' = y^2, y(0) = 1 blows up at t = 1: both stop with a too-small step."""

    def f(t, y):
        return y**2

    ref = solve_ivp(f, (0, 2), [1.0], method="RK45")  # scipy has no absolute step floor
    sol = integrate(no_aux(f), 0, [1.0], 2, rtol=1e-3, atol=1e-6, min_step=0.0)
    assert ref.status == -1
    assert sol.status == "failed" and isinstance(sol.error, StepSizeTooSmall)
    np.testing.assert_allclose(sol.t, ref.t, rtol=1e-12)
    assert sol.t[-1] == pytest.approx(1.0, abs=1e-3)


def test_rejects_backward_integration():
    with pytest.raises(ValueError, match="must exceed"):
        DormandPrince45(no_aux(decay), 1.0, [1.0], 0.0, rtol=1e-3, atol=1e-6)


def test_dense_solution_is_scipys_dense_output_across_steps_and_breakpoints():
    """The kept interpolants give scipy's OdeSolution at any t, and the end held beyond."""
    ref = solve_ivp(oscillator, (0, 5), [1.0, 0.0], method="RK45", rtol=1e-6, dense_output=True)
    sol = integrate(no_aux(oscillator), 0, [1.0, 0.0], 5, rtol=1e-6, atol=1e-6)
    t = np.linspace(0.0, 5.0, 1001)
    np.testing.assert_allclose(sol.dense(t), ref.sol(t).T, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(sol.dense(sol.t), sol.y)
    np.testing.assert_array_equal(sol.dense([-1.0, 7.0]), sol.y[[0, -1]])
    # with restarts at breakpoints the interpolant stays continuous and accurate
    broken = integrate(
        no_aux(oscillator), 0, [1.0, 0.0], 5, rtol=1e-9, atol=1e-12, breakpoints=[1.3, 2.0]
    )
    exact = np.column_stack([np.cos(2 * t), -2 * np.sin(2 * t)])
    np.testing.assert_allclose(broken.dense(t), exact, atol=1e-7)


def test_dense_solution_ends_at_a_located_event():
    """A step cut at an event keeps its own interpolant up to the crossing."""
    sol = integrate(
        no_aux(decay), 0, [2.0], 10, rtol=1e-8, atol=1e-10, guards=[lambda t, y: y[0] - 0.5]
    )
    t = np.linspace(0.0, sol.t[-1], 300)
    np.testing.assert_allclose(sol.dense(t)[:, 0], 2.0 * np.exp(-0.7 * t), rtol=1e-7)
    assert sol.dense([sol.t[-1]])[0, 0] == pytest.approx(sol.y[-1, 0], rel=1e-14)


@pytest.mark.parametrize("tol", [1e-2, 1e-4])
def test_boundary_exception_is_located_by_bisection_not_at_the_last_step(tol):
    """y' = 1 from 0: fun fails wherever y > 2.5. The integration ends within the
    boundary tolerance before t = 2.5, not at the last full step before it (steps
    of up to 1 s), and keeps the exception."""

    def fun(t, y):
        if y[0] > 2.5:
            raise Boom(f"y = {y[0]}")
        return np.ones(1), None

    sol = integrate(
        fun, 0, [0.0], 10, rtol=1e-6, atol=1e-9, max_step=1.0, boundary=(Boom,), boundary_tol=tol
    )
    assert sol.status == "boundary" and isinstance(sol.error, Boom)
    assert 2.5 - 2 * tol <= sol.t[-1] <= 2.5
    np.testing.assert_allclose(sol.y[:, 0], sol.t, atol=1e-12)
    # without boundary location the same failure ends at the last accepted step
    plain = integrate(fun, 0, [0.0], 10, rtol=1e-6, atol=1e-9, max_step=1.0, catch=(Boom,))
    assert plain.status == "failed" and plain.t[-1] < 2.5 - 0.1
