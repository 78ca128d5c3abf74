"""The study loop in-process: convergence, strategies, failures and their policy, resume."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from short_study import short_config

from altraj.common.domain import N_Z
from altraj.orchestrator.core.doe import adapted_lhs
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.reference import compute_reference
from altraj.orchestrator.store import StudyStore, load_study
from altraj.orchestrator.study import Study, StudyAborted, new_record
from altraj.worker.adapters.base import AdapterFailure, FailureClass
from altraj.worker.models.representative import evaluate_point

# A short scenario (40 s of the example ascent) keeps these tests fast.
config = short_config


@pytest.fixture(scope="module")
def reference():
    return compute_reference(config()).trajectory


def test_gp_study_converges_to_the_reference(reference):
    study = Study(config(stop={"budget": 60}), LocalEvaluator(evaluate_point), reference=reference)
    summary = study.run()
    assert summary.stop_reason in ("stagnation", "budget")
    errors = summary.error_vs_reference
    assert errors["alt_mean_pct"] < 0.05 and errors["mach_mean_pct"] < 0.05
    first = study.record.iterations[0].trajectory.attrs
    assert first["mach_mean_pct"] > errors["mach_mean_pct"]  # infill improved it
    ids = [r.job_id for r in study.record.doe]
    assert len(ids) == len(set(ids)) == summary.exact_calls


@pytest.mark.parametrize("strategy", ["random", "none"])
def test_other_strategies_run_to_their_stop(reference, strategy):
    cfg = config(infill={"strategy": strategy}, stop={"budget": 30})
    summary = Study(cfg, LocalEvaluator(evaluate_point), reference=reference).run()
    assert summary.exact_calls <= 30 and summary.error_vs_reference is not None
    if strategy == "none":
        assert summary.exact_calls == 30 and summary.iterations == 1


def failing_every(n, failure_class):
    calls = {"n": 0}

    def function(z):
        calls["n"] += 1
        if calls["n"] % n == 0:
            raise AdapterFailure(failure_class, "solver diverged", log_tail="residual 1e9")
        return evaluate_point(z)

    return function


def test_permanent_failures_are_stored_dropped_and_logged(caplog):
    cfg = config(stop={"budget": 30})
    study = Study(cfg, LocalEvaluator(failing_every(7, FailureClass.PERMANENT)))
    with caplog.at_level(logging.WARNING, logger="altraj.orchestrator.study"):
        summary = study.run()
    failed = [r for r in study.record.doe if not r.ok]
    assert summary.failed_calls == len(failed) > 0
    assert all(r.failure_class == "permanent" and r.log_tail == "residual 1e9" for r in failed)
    # the orchestrator logs every failed job with its class and message (issue 16, item 10)
    lines = [m for m in caplog.messages if m.startswith("job ") and " failed (" in m]
    assert len(lines) == len(failed)
    assert all("(permanent)" in m and m.endswith(": solver diverged") for m in lines)
    Z, Y = study.record.ok_arrays()
    assert np.isfinite(Y).all() and len(Z) == summary.exact_calls - len(failed)


def test_transient_failures_are_retried():
    evaluator = LocalEvaluator(failing_every(5, FailureClass.TRANSIENT), max_attempts=2)
    study = Study(config(stop={"budget": 25}), evaluator)
    summary = study.run()
    assert summary.failed_calls == 0
    assert any(r.attempt == 2 for r in study.record.doe)


def test_abort_policy_ends_the_study_with_a_clear_error(tmp_path):
    cfg = config(failures={"permanent": "abort"}, stop={"budget": 30})
    store = StudyStore.create(tmp_path / "s.h5", new_record(cfg))
    study = Study(cfg, LocalEvaluator(failing_every(3, FailureClass.PERMANENT)), store=store)
    with pytest.raises(StudyAborted, match="policy for that class is abort"):
        study.run()
    store.journal.close()
    assert any(not r.ok for r in load_study(tmp_path / "s.h5").doe)


class Killed(BaseException):  # not caught as a failure: like SIGKILL, it ends the loop
    pass


def test_resume_after_a_kill_does_not_re_evaluate(tmp_path):
    """Kill the loop mid-study (an exception out of the exact code), resume from the store:
    no finished point is evaluated again and the study completes."""
    cfg = config(stop={"budget": 34})
    path = tmp_path / "s.h5"
    evaluated: list[tuple[float, ...]] = []

    def dies_after(n):
        def function(z):
            if len(evaluated) == n:
                raise Killed
            evaluated.append(tuple(z))
            return evaluate_point(z)

        return function

    store = StudyStore.create(path, new_record(cfg))
    with pytest.raises(Killed):
        Study(cfg, LocalEvaluator(dies_after(26)), store=store).run()
    store.journal.close()  # the process is gone; the journal is all there is
    before = load_study(path)
    assert len(before.doe) == 26 and before.pending

    resumed = StudyStore.resume(path)
    seen = len(evaluated)
    summary = Study(cfg, LocalEvaluator(dies_after(10**9)), store=resumed).run()
    resumed.close()
    after = load_study(path)
    again = evaluated[seen:]
    assert not set(again) & set(evaluated[:seen])
    ids = [r.job_id for r in after.doe]
    assert len(ids) == len(set(ids)) == summary.exact_calls
    assert after.stop_reason


def test_async_mode_keeps_the_pool_full(reference):
    cfg = config(infill={"mode": "async"}, stop={"budget": 36})
    study = Study(cfg, LocalEvaluator(evaluate_point, slots=3), reference=reference)
    summary = study.run()
    assert summary.exact_calls <= 36
    sizes = [len(it.selected_job_ids) for it in study.record.iterations[:-1]]
    assert max(sizes) >= 2  # batches to fill idle slots, not one point at a time
    for it in study.record.iterations:
        assert it.selected_z.shape[1] == N_Z


@pytest.mark.parametrize("mode", ["sync-multi", "async"])
def test_a_short_batch_is_topped_up_to_the_slots_asked_for(reference, mode):
    """The strategy returns one point where k were asked for (as the gp batch does once
    every candidate is inside the duplicate radius): the loop fills the other k - 1
    slots with the farthest candidates instead of leaving those workers idle."""
    k = 4
    if mode == "async":
        cfg, evaluator = config(infill={"mode": "async"}), LocalEvaluator(evaluate_point, slots=k)
    else:
        cfg = config(infill={"points_per_iteration": k})
        evaluator = LocalEvaluator(evaluate_point)
    cfg = cfg.model_copy(update={"stop": cfg.stop.model_copy(update={"budget": 40})})
    study = Study(cfg, evaluator, reference=reference)
    asked: list[int] = []

    def one_point(context, count):
        asked.append(count)
        return context.candidates[:1]

    study.strategy.select_batch = one_point
    study.run()
    batches = [it for it in study.record.iterations if it.selected_job_ids]
    sent = [len(it.selected_job_ids) for it in batches]
    assert len(sent) == len(asked)
    # every batch the budget does not cut (room >= k: at most k in flight) is full
    far = [
        (n, a) for n, a, it in zip(sent, asked, batches, strict=True) if it.n_calls + 2 * k <= 40
    ]
    assert far and all(n == a for n, a in far)
    assert max(sent) == k  # not 1
    z = np.array([r.z for r in study.record.doe])
    assert len(np.unique(z.round(9), axis=0)) == len(z)  # the top-up repeats no point


class _SubmitWatch(LocalEvaluator):
    """Notes, at each infill submit, how many iterations the store's snapshot holds."""

    def __init__(self, path):
        super().__init__(evaluate_point)
        self.path, self.seen = path, []

    def submit(self, job_id, z):
        if job_id.startswith("it"):
            self.seen.append((int(job_id[2:6]), len(load_study(self.path).iterations)))
        super().submit(job_id, z)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_infill_is_sent_before_its_iteration_is_snapshotted(tmp_path, mode):
    """The snapshot rewrites the whole store; the workers need not wait for it: when a
    point of iteration i goes out, the snapshot holds iterations 0..i-1 only (the point
    itself is in the journal, which a resume reads)."""
    cfg = config(infill={"mode": mode}, stop={"budget": 26})
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, new_record(cfg))
    evaluator = _SubmitWatch(path)
    Study(cfg, evaluator, store=store).run()
    store.close()
    assert evaluator.seen and all(held == i for i, held in evaluator.seen)


def test_an_untrimmable_surrogate_still_gives_infill_points():
    """A DoE so poor that the GP mean of Cm has no trim at t = 0: the loop goes on,
    picks the initial flight condition, and recovers. (Which 4-point DoE is that poor
    depends on the model; seed 7 is one for the current engine, checked below.)"""
    cfg = config(infill={"initial_points": 4, "seed": 7}, stop={"budget": 14})
    study = Study(cfg, LocalEvaluator(evaluate_point))
    summary = study.run()
    assert summary.exact_calls == 14
    statuses = [it.trajectory.attrs["status"] for it in study.record.iterations]
    assert "no_trim" in statuses  # the poor DoE did make the surrogate untrimmable
    assert all(np.isfinite(it.trajectory.z).all() for it in study.record.iterations)
    assert statuses[-1] in ("final_time", "propellant_exhausted") or statuses[-1].startswith(
        "left_domain"
    )


def test_a_stopped_study_resumes_and_a_budget_can_be_extended(tmp_path):
    path = tmp_path / "s.h5"
    cfg = config(stop={"budget": 24})
    store = StudyStore.create(path, new_record(cfg))
    study = Study(cfg, LocalEvaluator(evaluate_point), store=store)
    study.request_stop()  # as SIGTERM or a Slurm time limit would
    assert study.run().stop_reason == "stopped"
    store.close()
    stopped_calls = len(load_study(path).doe)

    resumed = StudyStore.resume(path)
    summary = Study(cfg, LocalEvaluator(evaluate_point), store=resumed).run()
    resumed.close()
    assert summary.stop_reason in ("budget", "stagnation") and summary.exact_calls >= stopped_calls

    bigger = config(stop={"budget": 30, "rule": "budget"})
    resumed = StudyStore.resume(path)
    extended = Study(bigger, LocalEvaluator(evaluate_point), store=resumed).run()
    resumed.close()
    assert extended.exact_calls == 30 and extended.stop_reason == "budget"


def test_a_kill_while_journaling_the_initial_doe_still_resumes_it_whole(tmp_path):
    """Only 3 of the 20 initial points reached the journal before the kill."""
    cfg = config(stop={"budget": 24})
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, new_record(cfg))
    points = adapted_lhs(20, cfg.prior, cfg.domain.to_domain(), cfg.infill.seed)
    for k in range(3):
        store.submitted(f"doe-{k:02d}", points[k], 0)
    store.journal.close()
    resumed = StudyStore.resume(path)
    study = Study(cfg, LocalEvaluator(evaluate_point), store=resumed)
    study.run()
    resumed.close()
    initial = [r for r in load_study(path).doe if r.job_id.startswith("doe-")]
    assert sorted(r.job_id for r in initial) == [f"doe-{k:02d}" for k in range(20)]
    np.testing.assert_allclose(
        np.array([r.z for r in sorted(initial, key=lambda r: r.job_id)]), points
    )


def test_reading_jobs_in_flight_while_another_thread_records_results(tmp_path):
    """The dispatcher records results on its own thread while the loop picks infill."""
    import threading

    from altraj.orchestrator.store import DoeRow

    cfg = config()
    store = StudyStore.create(tmp_path / "s.h5", new_record(cfg))
    study = Study(cfg, LocalEvaluator(evaluate_point), store=store)
    z = np.array([25_000.0, 6.0, 2.0, 3.0, 0.02, 300.0])
    for k in range(3000):
        store.record.pending[f"j{k}"] = (z, 1)
    done = threading.Event()

    def recorder():
        for k in range(3000):
            store.finished(DoeRow(f"j{k}", z, np.ones(4), iteration=1))
        done.set()

    thread = threading.Thread(target=recorder)
    thread.start()
    while not done.is_set():
        # no "dict changed size" error
        assert all(len(z) == N_Z for z, _ in study._pending_items().values())
    thread.join()
    store.close()


@pytest.mark.parametrize("policy", ["refit", "every_k", "gradient"])
def test_a_resumed_study_makes_the_same_design_as_one_never_stopped(tmp_path, policy):
    """Budget B then resumed to 60 vs straight to 60 (sync): the same rows in the same
    order. B is an iteration boundary of the straight run (a budget that cuts an
    iteration's points short evaluates fewer points, so the designs must differ there)."""

    def cfg(budget):
        return config(
            stop={"rule": "budget", "budget": budget}, surrogate={"update_policy": policy}
        )

    straight = Study(cfg(60), LocalEvaluator(evaluate_point))
    straight.run()
    boundaries = [it.n_calls for it in straight.record.iterations]
    stop_at = min(boundaries, key=lambda n: abs(n - 30))
    assert 20 < stop_at < 60

    path = tmp_path / "s.h5"
    store = StudyStore.create(path, new_record(cfg(stop_at)))
    assert Study(cfg(stop_at), LocalEvaluator(evaluate_point), store=store).run().exact_calls == (
        stop_at
    )
    store.close()
    resumed = StudyStore.resume(path)
    Study(cfg(60), LocalEvaluator(evaluate_point), store=resumed).run()
    resumed.close()
    after = load_study(path)

    assert [r.job_id for r in after.doe] == [r.job_id for r in straight.record.doe]
    np.testing.assert_allclose(
        [r.z for r in after.doe], [r.z for r in straight.record.doe], rtol=1e-9, atol=1e-12
    )
    assert len(after.iterations) == len(straight.record.iterations)


def test_sync_multi_point_iterations_fill_the_requested_number_of_workers(reference):
    """points_per_iteration = 6: the first iteration proposes 6 distinct new points (the
    paper's rule gives at most 4) and the study still converges. Later batches may be
    shorter: a batch stops when no candidate is left outside the duplicate radius (5 % of
    the GP length scales, infill.py), which on this short, smooth ascent happens after
    the first iteration (tests/test_infill.py covers that rule on its own)."""
    cfg = config(infill={"points_per_iteration": 6}, stop={"budget": 60})
    study = Study(cfg, LocalEvaluator(evaluate_point), reference=reference)
    summary = study.run()
    sizes = [len(it.selected_job_ids) for it in study.record.iterations[:-1]]
    assert sizes and sizes[0] == 6 and all(0 < n <= 6 for n in sizes)
    z = np.array([r.z for r in study.record.doe])
    assert len(np.unique(z.round(12), axis=0)) == len(z)
    assert summary.error_vs_reference["alt_mean_pct"] < 1.0


def test_sync_collection_journals_results_together_in_the_same_design(tmp_path):
    """The initial DoE's in-process results (one a call) share journal fsyncs: fewer
    finishing appends than results; the DoE is the design, in order, all recorded."""
    cfg = config(stop={"budget": 20})
    store = StudyStore.create(tmp_path / "s.h5", new_record(cfg))
    appends: list[int] = []
    append = store.journal.append

    def counting(*events):
        appends.append(sum(e["event"] == "finished" for e in events))
        append(*events)

    store.journal.append = counting
    Study(cfg, LocalEvaluator(evaluate_point), store=store).run()
    store.close()
    finished = [n for n in appends if n]
    assert sum(finished) == 20 and len(finished) < 20, finished
    doe = sorted(load_study(tmp_path / "s.h5").doe, key=lambda r: r.job_id)
    design = adapted_lhs(20, cfg.prior, cfg.domain.to_domain(), cfg.infill.seed)
    np.testing.assert_allclose(np.array([r.z for r in doe]), design)
