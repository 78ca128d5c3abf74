"""The plausibility gate, failure-aware infill and the cancellable decision (issue 16,
items 1-2), on in-process studies of the representative model with misbehaving
wrappers around it."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from ambiance import Atmosphere
from short_study import short_config

from altraj.common.domain import IDX_CD
from altraj.orchestrator.core.failures import avoid_mask, failure_probability
from altraj.orchestrator.core.plausibility import default_bounds, outlier_reason
from altraj.orchestrator.core.rk45 import StepSizeTooSmall, integrate
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.reference import compute_reference
from altraj.orchestrator.study import Study
from altraj.worker.adapters.base import AdapterFailure, FailureClass
from altraj.worker.models.representative import evaluate_point

# A short scenario (40 s of the example ascent) keeps these tests fast.
config = short_config


@pytest.fixture(scope="module")
def reference():
    return compute_reference(config()).trajectory


def test_default_bounds_follow_the_domain_and_an_independent_atmosphere():
    cfg = config()
    bounds = default_bounds(cfg.domain.to_domain(), cfg.vehicle.reference_area_m2)
    air = Atmosphere(cfg.domain.altitude_m[0])
    mdot = air.density[0] * cfg.domain.mach[1] * air.speed_of_sound[0]
    assert bounds.hi[3] == pytest.approx(mdot * cfg.vehicle.reference_area_m2, rel=1e-4)
    assert bounds.lo[3] == 0.0 and (bounds.hi[:3] == 5.0).all() and (bounds.lo[:3] == -5.0).all()
    assert bounds.violation(np.array([0.02, 0.1, 0.0, 10.0])) is None
    reason = bounds.violation(np.array([1e30, 0.1, 0.0, -1.0]))
    assert reason.startswith("implausible: CD = 1e+30 outside") and "mdot_air = -1" in reason


def test_every_representative_output_on_the_domain_passes_the_default_bounds():
    """The defaults must never reject the physics they guard: 2000 random points."""
    cfg = config()
    domain = cfg.domain.to_domain()
    bounds = default_bounds(domain, cfg.vehicle.reference_area_m2)
    rng = np.random.default_rng(3)
    z = domain.from_unit(rng.random((2000, 6)))
    for y in (evaluate_point(row) for row in z):
        assert bounds.violation(y) is None


def test_outlier_reason_counts_standard_deviations():
    mean, var = np.zeros(4), np.full(4, 1e-4)
    assert outlier_reason(np.full(4, 0.05), mean, var, sigma=10) is None  # 5 sd
    reason = outlier_reason(np.array([0.0, 0.2, 0.0, 0.0]), mean, var, sigma=10)
    assert reason.startswith("outlier: CL = 0.2 is 20 predictive")
    assert outlier_reason(np.zeros(4), mean, np.zeros(4), sigma=10) is None  # exact


def corrupt(calls, value):
    """evaluate_point, with CD replaced by ``value`` at the given call numbers (1-based)."""
    count = {"n": 0}

    def function(z):
        count["n"] += 1
        y = evaluate_point(z)
        if count["n"] in calls:
            y = y.copy()
            y[IDX_CD] = value
        return y

    return function


@pytest.mark.parametrize("value", [1e30, 1e6])
def test_a_garbage_cd_is_rejected_with_a_reason_and_the_study_is_right(reference, value):
    # 1e30 during a DoE where many points failed, 1e6 in a clean one (issue 16, defect 1)
    study = Study(
        config(stop={"budget": 45}), LocalEvaluator(corrupt({5, 23}, value)), reference=reference
    )
    start = time.perf_counter()
    summary = study.run()
    assert time.perf_counter() - start < 120
    rejected = [r for r in study.record.doe if r.failure_class == "implausible"]
    assert [r.job_id for r in rejected] == [study.record.doe[4].job_id, study.record.doe[22].job_id]
    assert all(f"CD = {value:.6g} outside [-5, 5]" in r.message for r in rejected)
    assert float(eval(rejected[0].diagnostics["rejected_y"])[0]) == value
    assert summary.failed_calls == 2
    assert summary.error_vs_reference["alt_mean_pct"] < 0.05
    assert summary.error_vs_reference["mach_mean_pct"] < 0.05


def test_a_one_off_outlier_is_re_evaluated_and_only_the_repeat_is_kept(reference):
    # call 21 is the first infill point: CD + 0.5 (inside the bounds, ~50 standard
    # deviations off any fit of the 20-point DoE), once
    count = {"n": 0}

    def glitch(z):
        count["n"] += 1
        y = evaluate_point(z)
        return y + np.array([0.5, 0, 0, 0]) if count["n"] == 21 else y

    cfg = config(stop={"budget": 40}, plausibility={"outlier_sigma": 6.0})
    study = Study(cfg, LocalEvaluator(glitch), reference=reference)
    summary = study.run()
    by_id = {r.job_id: r for r in study.record.doe}
    suspect = study.record.doe[20]
    assert (
        suspect.failure_class == "outlier" and "predictive standard deviations" in suspect.message
    )
    repeats = study.record.extra["reevaluations"]
    (repeat_id,) = [k for k, v in repeats.items() if v == suspect.job_id]
    assert by_id[repeat_id].ok and np.array_equal(by_id[repeat_id].z, suspect.z)
    assert summary.error_vs_reference["mach_mean_pct"] < 0.05


def test_a_reproduced_outlier_is_kept_as_data():
    cfg = config(stop={"budget": 30}, plausibility={"outlier_sigma": 1e-9})  # all suspect
    study = Study(cfg, LocalEvaluator(evaluate_point))
    study.run()
    repeats = study.record.extra["reevaluations"]
    assert repeats, "every infill result is suspect at sigma = 1e-9, so each is re-evaluated"
    by_id = {r.job_id: r for r in study.record.doe}
    kept = [by_id[k] for k in repeats if k in by_id]
    assert kept and all(r.ok and r.diagnostics["reproduces"] == repeats[r.job_id] for r in kept)


def test_failure_probability_and_neighbourhood():
    domain = config().domain.to_domain()
    centre = domain.from_unit(np.full((1, 6), 0.5))
    far_away = domain.from_unit(np.full((1, 6), 0.9))
    near = domain.from_unit(np.full((1, 6), 0.5 + 0.005))
    z = np.vstack([near, far_away])
    mask = avoid_mask(z, centre, np.empty((0, 6)), domain, radius=0.02, bandwidth=None)
    assert mask.tolist() == [True, False]
    p = failure_probability(z, centre, np.empty((0, 6)), domain, bandwidth=0.02)
    assert p[0] > 0.99 and p[1] < 1e-6
    # successes around the failure outweigh it
    ok = domain.from_unit(0.5 + 0.01 * np.random.default_rng(0).standard_normal((20, 6)))
    assert failure_probability(near, centre, ok, domain, bandwidth=0.02)[0] < 0.5


def fails_near_first_infill():
    """Fails permanently around the first infill point (a region, not a point)."""
    state = {"n": 0, "centre": None}
    domain = config().domain.to_domain()
    sent = []

    def function(z):
        state["n"] += 1
        sent.append(np.array(z))
        if state["n"] == 21:
            state["centre"] = domain.to_unit(np.atleast_2d(z))[0]
        c = state["centre"]
        if c is not None and np.linalg.norm(domain.to_unit(np.atleast_2d(z))[0] - c) < 0.05:
            raise AdapterFailure(FailureClass.PERMANENT, "solver diverged here")
        return evaluate_point(z)

    return function, sent, domain


def test_a_failed_point_and_its_neighbourhood_are_never_requested_again(reference):
    function, _, domain = fails_near_first_infill()
    study = Study(config(stop={"budget": 40}), LocalEvaluator(function), reference=reference)
    study.run()
    rows = study.record.doe
    failed = [r for r in rows if r.failure_class == "permanent"]
    assert failed and len(rows) > rows.index(failed[0]) + 3
    for row in rows:  # every point chosen after a failure keeps away from it
        earlier = [f.z for f in failed if f.iteration < row.iteration]
        if earlier:
            d = np.linalg.norm(
                domain.to_unit(np.array(earlier)) - domain.to_unit(row.z[None]), axis=1
            )
            assert d.min() >= 0.02 - 1e-12, (row.job_id, d.min())


def test_an_iteration_whose_points_all_failed_does_not_count_toward_stagnation():
    calls = {"n": 0}

    def infill_fails(z):
        calls["n"] += 1
        if calls["n"] > 20:
            raise AdapterFailure(FailureClass.PERMANENT, "no converged solution")
        return evaluate_point(z)

    cfg = config(stop={"budget": 40, "patience": 1, "window": 1, "tolerance": 1e-3})
    study = Study(cfg, LocalEvaluator(infill_fails))
    summary = study.run()
    assert summary.stop_reason != "stagnation"
    assert "did not count toward stagnation" in summary.stop_message
    assert all(np.isinf(it.change) for it in study.record.iterations)
    assert all(it.trajectory.attrs.get("no_new_data") for it in study.record.iterations[1:])


def test_the_step_floor_ends_an_integration_stuck_near_t0():
    """A right-hand side whose error estimate never passes (issue 16: h ~ 4e-24 s at
    t ~ 2e-18 s) now fails fast instead of spinning."""
    calls = {"n": 0}

    def wild(t, y):
        calls["n"] += 1
        return np.array([1e300 * np.sin(1e30 * t) + 1e150 * calls["n"] % 7]), None

    start = time.perf_counter()
    with np.errstate(all="ignore"):
        sol = integrate(wild, 0.0, [0.0], 120.0, rtol=1e-6, atol=1e-9)
    assert time.perf_counter() - start < 1.0
    assert sol.status == "failed" and isinstance(sol.error, StepSizeTooSmall)


def test_a_stop_request_ends_a_long_decision_within_a_second():
    study = Study(config(stop={"budget": 30}), LocalEvaluator(evaluate_point))
    bank = study.bank
    slow_evaluate, slow_cm, slow_line = bank.evaluate, bank.pitching_moment, bank.along_delta

    def sleepy(method):
        def call(z):
            time.sleep(0.02)  # a stuck integration: ~100 RHS per 2 s, minutes per flight
            return method(z)

        return call

    fitted = threading.Event()
    original_fit = bank.fit

    def fit(*args, **kwargs):
        out = original_fit(*args, **kwargs)
        bank.evaluate, bank.pitching_moment = sleepy(slow_evaluate), sleepy(slow_cm)
        bank.along_delta = sleepy(slow_line)  # the trim's path: one line per trim
        fitted.set()
        return out

    bank.fit = fit
    stopped_at = {}

    def stopper():
        fitted.wait(60)
        time.sleep(0.5)
        stopped_at["t"] = time.perf_counter()
        study.request_stop()

    threading.Thread(target=stopper, daemon=True).start()
    summary = study.run()
    assert summary.stop_reason == "stopped"
    assert time.perf_counter() - stopped_at["t"] < 1.0
