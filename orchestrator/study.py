"""The active-learning study loop (paper Sec. 3.1.1, Fig. 4) over an Evaluator.

initial adapted-LHS DoE -> evaluate -> fit the GP bank -> surrogate trajectory ->
infill -> evaluate -> ... -> stop (stagnation or budget). The loop is the thin
shell around the pure core (:mod:`altraj.orchestrator.core`): it owns the order of the
steps, the store and the progress events, and talks to the exact code only
through an :class:`altraj.orchestrator.evaluator.Evaluator`, so it runs unchanged on the
in-process evaluator and on the Zenoh worker pool.

The pluggable pieces are chosen from the config by name through registries:
the infill strategy (``infill.strategy``, :mod:`altraj.orchestrator.core.strategies`:
``gp``, the paper's; ``random``; ``none``, offline: one adapted-LHS DoE of the
budget's size, fitted once), the stop rule (``stop.rule``,
:mod:`altraj.orchestrator.core.stop_rules`) and the model-update policy
(``surrogate.update_policy``, :mod:`altraj.orchestrator.core.updating`).

Modes: ``sync`` (the paper: an iteration's points are all evaluated before the
refit) and ``async`` (pool filling: refit on every returned result and keep
every idle worker busy with batch points conditioned on the ones in flight).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_DELTA
from altraj.common.errors import UserError
from altraj.orchestrator import provenance
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.aero import DeltaLine, delta_line
from altraj.orchestrator.core.band import (
    N_STORED,
    BandResult,
    band_from_trajectories,
    band_samples,
    sample_trajectories,
)
from altraj.orchestrator.core.calibration import (
    HyperparameterMixture,
    fit_warnings,
    hyperparameter_mixture,
)
from altraj.orchestrator.core.doe import adapted_lhs
from altraj.orchestrator.core.dynamics import TrimmedDynamics
from altraj.orchestrator.core.failures import avoid_mask
from altraj.orchestrator.core.gp import GPBank
from altraj.orchestrator.core.infill import (
    dedup_tolerance,
    select_farthest,
    trajectory_candidates,
)
from altraj.orchestrator.core.metrics import (
    AccuracyMetric,
    calls_to_accuracy,
    flight_values,
    headline_error_pct,
)
from altraj.orchestrator.core.plausibility import (
    OutputBounds,
    bounds_with_overrides,
    default_bounds,
    outlier_reason,
)
from altraj.orchestrator.core.stop_rules import LoopState, StopHistory, decide, make_stop_rule
from altraj.orchestrator.core.stopping import StagnationMonitor, StopDecision
from altraj.orchestrator.core.strategies import STRATEGIES, InfillContext
from altraj.orchestrator.core.trajectory import Trajectory, integrate_trajectory
from altraj.orchestrator.core.trim import TrimError
from altraj.orchestrator.core.updating import UPDATE_POLICIES, UpdatePolicy
from altraj.orchestrator.evaluator import EvaluationResult, Evaluator
from altraj.orchestrator.store import (
    DoeRow,
    IterationRecord,
    StudyRecord,
    StudyStore,
    TrajectoryArrays,
)

if TYPE_CHECKING:  # imported where a study estimates its error (not the default)
    from altraj.orchestrator.core.error_estimate import ErrorEstimate

GRID_POINTS = 201  # common time grid of the stagnation rule
GROUP_COMMIT_S = 0.05  # sync collection: results back within this share one fsync [s]
TRIM_SWEEP = 5  # elevator settings offered for infill where the surrogate cannot trim

ProgressSink = Callable[[dict[str, Any]], None]
log = logging.getLogger(__name__)

log = logging.getLogger("altraj.orchestrator.study")

# failure_class of rows the plausibility gate took out of the DoE (docs/adapters.md)
IMPLAUSIBLE, OUTLIER, REFUSED = "implausible", "outlier", "wrong_adapter"


class Cancelled(BaseException):  # not an error: a stop request during a decision
    """Raised inside a surrogate integration when a stop was requested."""


class _CancellableProvider:
    """The surrogate as the dynamics see it, checking for a stop request at every
    evaluation (every RK45 stage and trim iteration), so that SIGTERM ends a long or
    stuck integration within a fraction of a second."""

    def __init__(self, inner: Any, stop: threading.Event) -> None:
        self.inner, self.stop = inner, stop

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.stop.is_set():
            raise Cancelled
        return self.inner.evaluate(z)

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.stop.is_set():
            raise Cancelled
        return self.inner.pitching_moment(z)

    def along_delta(self, z: NDArray[np.float64]) -> DeltaLine:
        """The inner provider along the elevator axis (one trim; checked once per trim)."""
        if self.stop.is_set():
            raise Cancelled
        return delta_line(self.inner, z)


class _StopNow(Exception):
    """Raised inside the loop when a stop was requested and nothing runs any more."""


class StudyAborted(UserError):
    """The study cannot go on (e.g. every worker is gone); the store keeps what is done."""


@dataclass(frozen=True)
class StudySummary:
    strategy: str
    seed: int
    exact_calls: int
    failed_calls: int
    iterations: int
    stop_reason: str
    stop_message: str
    wall_s: float
    error_vs_reference: dict[str, float] | None
    #: per iteration: {"iteration", "calls", "alt_mean_pct", "mach_mean_pct", "error_pct"}
    error_history: list[dict[str, Any]] | None = None
    #: exact calls to get and stay below 0.1, 0.01, 0.001 % (metrics.calls_to_accuracy)
    calls_to_accuracy: dict[str, int | None] | None = None
    #: the metric's floor [%]: the production-tolerance direct run against the reference
    metric_floor: dict[str, float] | None = None


def new_record(config: StudyConfig, study: str = "study") -> StudyRecord:
    return StudyRecord(
        study=study,
        strategy=config.infill.strategy,
        seed=config.infill.seed,
        config_json=config.model_dump_json(),
    )


def trajectory_arrays(traj: Trajectory, std: NDArray[np.float64] | None = None) -> TrajectoryArrays:
    return TrajectoryArrays(
        t=traj.t,
        states=traj.states,
        z=traj.z,
        std=std,
        dense=None if traj.dense is None else traj.dense.coefficients,
        attrs={
            "status": traj.status,
            "message": traj.message,
            "rhs_evaluations": traj.rhs_evaluations,
        },
    )


def reference_errors(
    reference: TrajectoryArrays, traj: TrajectoryArrays, config: StudyConfig | None = None
) -> dict[str, float]:
    """Errors [%] of a stored trajectory against a stored reference, on the grid of
    ``config`` (default: the default grid); both from their dense outputs (Fig. 13)."""
    from altraj.orchestrator.reference import dense_of, metric_of

    return metric_of(reference, config or StudyConfig()).errors(dense_of(traj))


def error_history(iterations: list[IterationRecord]) -> list[dict[str, Any]]:
    """The errors against the reference after every iteration that has them, with the
    exact calls made when its surrogate was fitted (the x of the Fig. 13 analogue)."""
    history = []
    for it in iterations:
        attrs = it.trajectory.attrs
        if "alt_mean_pct" not in attrs:
            continue
        alt, mach = float(attrs["alt_mean_pct"]), float(attrs["mach_mean_pct"])
        history.append(
            {
                "iteration": it.index,
                "calls": it.n_calls,
                "alt_mean_pct": alt,
                "mach_mean_pct": mach,
                "error_pct": headline_error_pct(alt, mach),
            }
        )
    return history


class Study:
    """One active-learning study; :meth:`run` drives it to its stop."""

    def __init__(
        self,
        config: StudyConfig,
        evaluator: Evaluator,
        record: StudyRecord | None = None,
        store: StudyStore | None = None,
        reference: TrajectoryArrays | None = None,
        on_progress: ProgressSink | None = None,
        adapter: str = "",
    ) -> None:
        self.config = config
        self.evaluator = evaluator
        self.store = store
        self.record = store.record if store is not None else (record or new_record(config))
        declared = self.record.extra.get("adapter", "")
        if adapter and declared and adapter != declared:
            raise UserError(f"the study declares adapter {declared!r}, not {adapter!r}")
        self.adapter = adapter or declared  # the declared adapter's identity ("": any)
        if self.adapter:
            self.record.extra["adapter"] = self.adapter
        self.reference = reference
        self.metric: AccuracyMetric | None = None
        if reference is not None:
            from altraj.orchestrator.reference import metric_of

            self.record.reference = reference
            self.metric = metric_of(reference, config)
        self.on_progress = on_progress or (lambda event: None)
        self.domain = config.domain.to_domain()
        self.strategy = STRATEGIES.get(config.infill.strategy)(config)
        self.stop_rule = make_stop_rule(config.stop)
        self._restore_loop_state(self.record.extra)  # sets monitor, updater, bank
        self.grid = np.linspace(0.0, config.integrator.t_final_s, GRID_POINTS)
        self.band: BandResult | None = None  # the last iteration's band on self.grid
        self.error: ErrorEstimate | None = None  # the last iteration's error estimate
        self._mixture: HyperparameterMixture | None = None  # hyperparameter draws
        self._fit_warnings: set[str] = set()
        self._start = time.perf_counter()
        self._stop_requested = threading.Event()
        self._abort_reason: str | None = None
        self._lock = store.lock if store is not None else threading.RLock()
        self._last: IterationRecord | None = None
        self._deciding = False  # a fit or a surrogate integration is running
        p = config.plausibility
        self.bounds: OutputBounds = bounds_with_overrides(
            default_bounds(self.domain, config.vehicle.reference_area_m2),
            (p.cd, p.cl, p.cm, p.mdot_air_kg_s),
        )
        self._reevaluate: list[tuple[NDArray[np.float64], str]] = []  # (z, suspect job id)

    # -- control and status (called from other threads) ---------------------------------
    def request_stop(self) -> None:
        """Stop now: no job is handed out any more; the jobs running are still collected,
        the queued ones stay pending in the store (``--resume`` sends them again)."""
        self._stop_requested.set()
        stop_leasing = getattr(self.evaluator, "stop_leasing", None)
        if stop_leasing is not None:
            stop_leasing()

    def _stopped_with_nothing_running(self) -> bool:
        """A stop was requested and no job is running any more (queued ones never start)."""
        running = getattr(self.evaluator, "running", None)
        return self._stop_requested.is_set() and (running is None or running() == 0)

    def interrupt_decision(self) -> None:
        """From a signal handler (main thread): if a decision (fit, integration, band)
        is running, end it now by raising :class:`Cancelled` where it is; else nothing.
        The surrogate also checks for a stop at every evaluation (other threads)."""
        if self._deciding:
            raise Cancelled

    def _pending_items(self) -> dict[str, tuple[NDArray[np.float64], int]]:
        """A copy of the jobs in flight, taken under the store's lock: the dispatcher's
        thread records results (and so removes pending jobs) while the loop reads."""
        with self._lock:
            return dict(self.record.pending)

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested.is_set()

    def abort(self, reason: str) -> None:
        """Give up at the next wait, even on jobs in flight (they stay pending in the store)."""
        self._abort_reason = reason

    def _failure_action(self, failure_class: str) -> str:
        """The configured action ("drop" or "abort") for a final failure of this class."""
        return getattr(self.config.failures, failure_class or "permanent", "drop")

    def _check_abort(self) -> None:
        if self._abort_reason is not None:
            if self.store is not None:
                self.store.flush()
            raise StudyAborted(self._abort_reason)

    def status(self) -> dict[str, Any]:
        """The study's part of the status snapshot (JSON-able, cheap, thread-safe)."""
        last = self._last
        return {
            "iteration": None if last is None else last.index,
            "state": "stopped" if self.record.stop_reason else "running",
            "strategy": self.config.infill.strategy,
            "mode": self.config.infill.mode,
            "calls_done": self.calls,
            "calls_budget": self.config.stop.budget,
            "trajectory_change": None if last is None or np.isinf(last.change) else last.change,
            "max_std": None if last is None else last.max_std.tolist(),
            "stop_reason": self.record.stop_reason or None,
            "adapter": self.adapter,
            "predicted_stop": self._predicted_stop(),
            "vehicle": self.config.vehicle.to_vehicle().configurable(),  # docs/protocol.md
        }

    # -- resume -------------------------------------------------------------------------
    def _loop_state(self) -> dict[str, Any]:
        """What the next iteration starts from besides the DoE (JSON-able): the stop
        rule's memory, the GP bank's hyperparameters and fit counter, the update
        policy's counters."""
        return {
            "stagnation": self.monitor.state_dict(),
            "surrogate": self.bank.state_dict(),
            "update_policy": self.updater.state_dict(),
        }

    def _restore_loop_state(self, state: dict[str, Any]) -> None:
        """Set the monitor, the GP bank and the update policy from a :meth:`_loop_state`
        (fresh ones when empty), so a resumed study decides as one never stopped."""
        stagnation = state.get("stagnation")
        self.monitor = (
            StagnationMonitor.from_state(stagnation)
            if stagnation
            else StagnationMonitor.from_config(self.config.stop)
        )
        self.bank = GPBank(self.domain, self.config.surrogate, seed=self.config.infill.seed)
        self.bank.load_state(state.get("surrogate") or {}, *self.record.ok_arrays())
        self.updater: UpdatePolicy = UPDATE_POLICIES.get(self.config.surrogate.update_policy)(
            self.config.surrogate
        )
        self.updater.load_state(state.get("update_policy") or {})

    def _reopen_last_iteration(self) -> None:
        """A study reopened after a stop on request or on its budget redoes its last
        iteration when that one selected nothing (it was the stop): from the state it
        started from, so the design continues as if the study had never stopped."""
        before = self.record.extra.get("before_iteration")
        if before and self.record.iterations and not self.record.iterations[-1].selected_job_ids:
            self.record.iterations.pop()
            self._last = self.record.iterations[-1] if self.record.iterations else None
            self._restore_loop_state(before)

    # -- bookkeeping --------------------------------------------------------------------
    @property
    def calls(self) -> int:
        """Exact calls made so far: every finished job, failed ones included."""
        return len(self.record.doe)

    def _emit(self, event: str, **fields: Any) -> None:
        self.on_progress({"event": event, "calls": self.calls, **fields})

    def _register(self, points: NDArray[np.float64], prefix: str, iteration: int) -> list[str]:
        """Give each point a job id and journal it as submitted (before it is sent).

        An id already used is skipped: after a kill between journaling an iteration's
        points and its snapshot, the resumed loop redoes that iteration with the same
        prefix while the journal already holds (and the dispatcher may still run)
        ``<prefix>-00``...; reusing one would mix two points under one id.
        """
        jobs: list[tuple[str, NDArray[np.float64], int]] = []
        taken = self.record.finished_ids | set(self._pending_items())
        k = 0
        for z in np.atleast_2d(points):
            while (job_id := f"{prefix}-{k:02d}") in taken:
                k += 1
            k += 1
            jobs.append((job_id, z, iteration))
        self._journal_submitted(jobs)
        return [job_id for job_id, _, _ in jobs]

    def _journal_submitted(self, jobs: list[tuple[str, NDArray[np.float64], int]]) -> None:
        """Journal (job id, z, iteration) as submitted, all with one fsync."""
        if self.store is not None:
            self.store.submitted_many(jobs)
        else:
            for job_id, z, iteration in jobs:
                self.record.pending[job_id] = (np.asarray(z, float), iteration)

    def _send(self, ids: list[str]) -> None:
        for job_id in ids:
            self.evaluator.submit(job_id, self.record.pending[job_id][0])

    def record_results(self, results: Sequence[EvaluationResult]) -> None:
        """Record finished jobs that arrived together with one journal fsync (group
        commit; idempotent by job id; durable before it returns)."""
        rows = [self._doe_row(result) for result in results]
        if self.store is not None:
            new = self.store.finished(*rows)
        else:
            new = []
            for row in rows:
                if row.job_id not in self.record.finished_ids:
                    self.record.doe.append(row)
                    self.record.pending.pop(row.job_id, None)
                    new.append(row)
        for r in new:
            if not r.ok:
                log.warning(
                    "job %s failed (%s) on %s: %s", r.job_id, r.failure_class, r.worker, r.message
                )
            if not r.ok and self._failure_action(r.failure_class) == "abort":
                self.abort(
                    f"job {r.job_id} failed ({r.failure_class}) and the policy for that "
                    f"class is abort: {r.message}"
                )
            self._emit(
                "job_finished" if r.ok else "job_failed",
                job_id=r.job_id,
                worker=r.worker,
                failure_class=r.failure_class,
                message=r.message,
                log_tail=r.log_tail[-2000:],
                adapter=r.adapter,
                diagnostics=r.diagnostics,
            )

    def _doe_row(self, result: EvaluationResult) -> DoeRow:
        """The row of a finished job, through the plausibility gate's bounds (and the
        declared adapter): a refused result is a failed row with the reason."""
        _, iteration = self.record.pending.get(result.job_id, (result.z, -1))
        y, failure_class, message = result.y, str(result.failure_class or ""), result.message
        diagnostics = dict(result.diagnostics)
        refused, gate = self._refusal(result), REFUSED
        if refused is None and y is not None:
            refused, gate = self.bounds.violation(y), IMPLAUSIBLE
        if refused is not None:
            failure_class = gate
            if y is not None:
                diagnostics["rejected_y"] = str([float(v) for v in y])
            y, message = None, refused
        return DoeRow(
            job_id=result.job_id,
            z=np.asarray(result.z, float),
            y=None if y is None else np.asarray(y, float),
            iteration=iteration,
            attempt=result.attempt,
            worker=result.worker,
            wall_s=result.wall_s,
            failure_class=failure_class,
            message=message,
            log_tail=result.log_tail,
            adapter=result.adapter,
            diagnostics=diagnostics,
        )

    def _refusal(self, result: EvaluationResult) -> str | None:
        """Why a result computed by another adapter than the study's is not data."""
        if not self.adapter or not result.adapter or result.adapter == self.adapter:
            return None
        return f"computed by adapter {result.adapter!r}, the study declares {self.adapter!r}"

    def _collect_all(self) -> None:
        """Wait until every submitted job has returned (the synchronous iteration). The
        results that come back within ``GROUP_COMMIT_S`` of each other are recorded
        together (one journal fsync; an in-process evaluator returns one at a time):
        nothing is decided before all are in, so the design is the same."""
        batch: list[EvaluationResult] = []
        opened = time.monotonic()
        try:
            while self.evaluator.pending():
                self._check_abort()
                if self._stopped_with_nothing_running():
                    raise _StopNow
                batch += self.evaluator.results(timeout=0.2)
                if time.monotonic() - opened >= GROUP_COMMIT_S:
                    done, batch = batch, []
                    self.record_results(done)
                    opened = time.monotonic()
        finally:
            self.record_results(batch)
        self._check_abort()

    # -- the steps ----------------------------------------------------------------------
    def _resubmit_pending(self) -> None:
        """After a resume: send again the jobs that were submitted but never finished."""
        in_flight = set(self.evaluator.pending())
        self._send([job_id for job_id in self._pending_items() if job_id not in in_flight])

    def _initial_doe(self, n: int, prefix: str) -> None:
        """Journal the initial DoE (ids ``<prefix>-NN``), send it and wait for it.

        The design is seeded, so on a resume before the first iteration it is rebuilt
        and only the points whose ids are not yet journaled are added: a kill half-way
        through journaling it must not leave a study with a truncated initial DoE."""
        if not self.record.iterations:
            points = adapted_lhs(n, self.config.prior, self.domain, self.config.infill.seed)
            taken = self.record.finished_ids | set(self._pending_items())
            self._journal_submitted(
                [
                    (job_id, z, 0)
                    for k, z in enumerate(points)
                    if (job_id := f"{prefix}-{k:02d}") not in taken
                ]
            )
            if self.store is not None:
                self.store.flush()
        self._resubmit_pending()
        self._collect_all()

    def _fit_and_fly(self) -> IterationRecord:
        self._screen_outliers()
        Z, Y = self.record.ok_arrays()
        self.record.extra["before_iteration"] = self._loop_state()
        self._deciding = True
        try:
            t0 = time.perf_counter()
            self.updater.update(self.bank, Z, Y)
            t1 = time.perf_counter()
            surrogate = _CancellableProvider(self.bank, self._stop_requested)
            traj = self._with_finite_inputs(integrate_trajectory(self.config, surrogate))
            variance = self.bank.predict_variance(traj.z)
            t2 = time.perf_counter()
            arrays = trajectory_arrays(traj, np.sqrt(np.maximum(variance, 0.0)))
            self._check_fit(arrays)
            self._draw_hyperparameters(Z, Y, arrays)
            self._estimate_error(traj, arrays)
            self._fly_band(traj, arrays)
        finally:
            self._deciding = False
        no_new_data = bool(self.record.iterations) and len(Z) == self.record.extra.get("ok_fit")
        if no_new_data:  # the new points all failed: the same fit is not "stagnation"
            change = float("inf")
            arrays.attrs["no_new_data"] = "every point since the last fit failed"
            self.record.extra["no_new_data"] = self.record.extra.get("no_new_data", 0) + 1
        else:
            change = self.monitor.update(flight_values(traj.states_at(self.grid)))
        self.record.extra["ok_fit"] = len(Z)
        arrays.attrs["reoptimised"] = self.updater.reoptimised
        self.record.extra.update(self._loop_state())
        it = IterationRecord(
            index=len(self.record.iterations),
            trajectory=arrays,
            selected_z=np.empty((0, 6)),
            selected_job_ids=[],
            n_calls=self.calls,
            change=change,
            max_std=arrays.std.max(axis=0),
            fit_s=t1 - t0,
            trajectory_s=t2 - t1,
        )
        if self.metric is not None:
            arrays.attrs.update(self.metric.errors(traj.solution))
        return it

    def _check_fit(self, arrays: TrajectoryArrays) -> None:
        """Hyperparameters at a bound or, after a re-optimisation, a fit off a stationary
        point (one likelihood-gradient evaluation): in the iteration's
        attrs (``fit_warnings``), and each warning the first time it occurs in this
        process in the log and as a ``fit_warning`` progress event."""
        gradient = self.bank.projected_gradient() if self.updater.reoptimised else None
        warnings = fit_warnings(self.bank, gradient)
        if warnings:
            arrays.attrs["fit_warnings"] = "\n".join(warnings)
        new = [line for line in warnings if line not in self._fit_warnings]
        for line in new:
            log.warning("fit: %s", line)
        if new:
            self._emit("fit_warning", warnings=new)
            self._fit_warnings.update(new)

    @property
    def mixture(self) -> HyperparameterMixture | None:
        """The hyperparameter mixture of the last iteration (None: plug-in, or not drawn)."""
        return self._mixture

    def _needs_error_estimate(self) -> bool:
        return (
            self.stop_rule.needs_error_estimate
            or self.strategy.needs_error_estimate
            or self.config.stop.error_estimate
        )

    def _draw_hyperparameters(
        self, Z: NDArray[np.float64], Y: NDArray[np.float64], arrays: TrajectoryArrays
    ) -> None:
        """The bank at ``surrogate.hyperparameter_draws`` importance-weighted hyperparameter
        draws (docs/band.md), seeded by (study seed, iteration), when the band or the
        error estimate needs them; their wall time in ``attrs["mixture_s"]``."""
        self._mixture = None
        draws = self.config.surrogate.hyperparameter_draws
        if draws == 0 or not (self._needs_error_estimate() or band_samples(self.config.stop)):
            return
        start = time.perf_counter()
        rng = np.random.default_rng([self.config.infill.seed, len(self.record.iterations), 7])
        self._mixture = hyperparameter_mixture(self.bank, Z, Y, draws, rng)
        arrays.attrs["mixture_s"] = time.perf_counter() - start

    def _estimate_error(self, traj: Trajectory, arrays: TrajectoryArrays) -> None:
        """The linearised error estimate (docs/band.md) when a rule, the strategy or
        ``stop.error_estimate`` asks for it: ``attrs`` ``error_alt_pct`` /
        ``error_mach_pct`` (the ``stop.error_confidence`` quantile of the mean relative
        error [%]) and ``error_s``. A trajectory of fewer than two points has none."""
        self.error = None
        if not self._needs_error_estimate() or len(traj.t) < 2:
            return
        from altraj.orchestrator.core.error_estimate import surrogate_error

        start = time.perf_counter()
        self.error = surrogate_error(self.config, self.bank, traj, self._mixture)
        pct = self.error.mean_error_pct(self.config.stop.error_confidence)  # cached
        arrays.attrs.update(
            error_alt_pct=float(pct[0]),
            error_mach_pct=float(pct[1]),
            error_s=time.perf_counter() - start,
        )

    def _screen_outliers(self) -> None:
        """Check the results that arrived since the last fit against that fit (the
        plausibility gate's outlier test, docs/adapters.md). A suspect row leaves the
        DoE (class ``outlier``); with policy ``reevaluate`` its point is queued for one
        more evaluation, and a re-evaluation that reproduces the suspect value is kept
        (the code means it; the surrogate was wrong)."""
        p = self.config.plausibility
        with self._lock:
            start = int(self.record.extra.get("screened", 0))
            rows = self.record.doe[start:]
            self.record.extra["screened"] = len(self.record.doe)
            if p.outlier_policy == "accept" or not self.bank.fitted:
                return
            if self.bank.n_train < p.outlier_min_points:
                return
            repeats: dict[str, str] = self.record.extra.setdefault("reevaluations", {})
            by_id = {r.job_id: r for r in self.record.doe}
            for row in (r for r in rows if r.ok):
                z = row.z.reshape(1, -1)
                mean = self.bank.predict_mean(z)[0]
                variance = self.bank.predict_variance(z)[0]
                reason = outlier_reason(row.y, mean, variance, p.outlier_sigma)
                if reason is None:
                    continue
                original = by_id.get(repeats.get(row.job_id, ""))
                if original is not None:
                    suspect = np.array(json.loads(original.diagnostics.get("rejected_y", "[]")))
                    if suspect.shape == row.y.shape and np.allclose(suspect, row.y, rtol=1e-6):
                        row.diagnostics["reproduces"] = original.job_id
                        continue  # the code gives the same value again: it is data
                row.diagnostics["rejected_y"] = str([float(v) for v in row.y])
                row.y, row.failure_class, row.message = None, OUTLIER, reason
                log.warning("job %s quarantined: %s", row.job_id, reason)
                if p.outlier_policy == "reevaluate" and original is None:
                    self._reevaluate.append((row.z.copy(), row.job_id))
                self._emit("job_rejected", job_id=row.job_id, message=reason)

    def _fly_band(self, traj: Trajectory, arrays: TrajectoryArrays) -> None:
        """The trajectory band (docs/band.md), when the stop rule needs one or
        ``stop.band_samples`` > 0: M posterior-sample trajectories, seeded by (study seed,
        iteration). Its relative width on the common grid goes to ``attrs["band_width"]``
        (and :attr:`band`), its h, Mach, alpha bounds on the mean trajectory's steps to
        ``band_lo`` / ``band_hi`` (N, 3)."""
        stop = self.config.stop
        n_samples = band_samples(stop)
        self.band = None
        if n_samples == 0:
            return
        start = time.perf_counter()
        seed = (self.config.infill.seed, len(self.record.iterations))
        banks = []
        if self._mixture is not None:
            rng = np.random.default_rng([*seed, 11])
            banks = self._mixture.resample(n_samples, rng)
        samples = sample_trajectories(self.config, self.bank, n_samples, seed, banks=banks)
        self.band = band_from_trajectories(samples, self.grid, stop.band_quantiles)
        on_steps = band_from_trajectories(samples, traj.t, stop.band_quantiles)
        arrays.band_lo, arrays.band_hi = on_steps.lo[:, :N_STORED], on_steps.hi[:, :N_STORED]
        arrays.attrs.update(
            band_width=self.band.relative_width,
            band_samples=n_samples,
            band_s=time.perf_counter() - start,
        )

    def _with_finite_inputs(self, traj: Trajectory) -> Trajectory:
        """A trajectory whose trim failed (status ``no_trim``) has no elevator at its last
        point; put the middle of the elevator range there (stored and plotted as such;
        :meth:`_candidates` adds the other elevator settings for infill)."""
        bad = ~np.isfinite(traj.z[:, IDX_DELTA])
        if not bad.any():
            return traj
        z = traj.z.copy()
        z[bad, IDX_DELTA] = float(np.mean(self.config.domain.delta_deg))
        return dataclasses.replace(traj, z=z)

    def _candidates(
        self, it: IterationRecord
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Where infill may go: the continuous surrogate trajectory (its accepted steps
        and a grid of ``infill.candidate_step_s`` between them, from the dense output;
        :func:`trajectory_candidates`), plus, when the surrogate found no trim, the last
        trimmed flight condition at elevator settings across the whole range: the exact
        Cm there is what the GP lacks to trim (the paper is silent; without this a study
        whose surrogate cannot trim at t = 0 would have a single, already known,
        candidate). Returns (t (m,) [s], NaN for the elevator sweep; z (m, 6);
        variance (m, 4))."""
        from altraj.orchestrator.reference import dense_of

        arrays = it.trajectory
        dynamics = TrimmedDynamics(self.config, self.bank)
        t, z = trajectory_candidates(
            arrays.t,
            arrays.z,
            dense_of(arrays),
            dynamics.aero_input,
            self.config.infill.candidate_step_s,
        )
        if arrays.attrs.get("status") == "no_trim":
            sweep = np.repeat(arrays.z[-1:], TRIM_SWEEP, axis=0)
            sweep[:, IDX_DELTA] = np.linspace(*self.config.domain.delta_deg, TRIM_SWEEP)
            t, z = np.append(t, np.full(TRIM_SWEEP, np.nan)), np.vstack([z, sweep])
        return t, z, self.bank.predict_variance(z)

    def _on_trajectory(
        self,
        it: IterationRecord,
        t: NDArray[np.float64],
        candidates: NDArray[np.float64],
        chosen: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """The chosen rows of ``candidates`` (times ``t``) with the elevator trimmed on the
        surrogate at their time (between steps it was interpolated); steps, sweep rows
        (t NaN), rows not among the candidates and points where the surrogate cannot
        trim keep their elevator."""
        from altraj.orchestrator.reference import dense_of

        dense = dense_of(it.trajectory)
        dynamics = TrimmedDynamics(self.config, self.bank)
        z = np.array(chosen, dtype=float).reshape(-1, 6)
        for row in z:
            match = np.flatnonzero(np.all(candidates == row, axis=1))
            tk = t[match[0]] if match.size else np.nan
            if np.isfinite(tk) and tk not in it.trajectory.t:
                with contextlib.suppress(TrimError):
                    row[:] = dynamics.rhs(float(tk), dense([tk])[0])[1]
        return z

    def _dedup_tol(self) -> NDArray[np.float64]:
        """Duplicate radii from the fitted length scales (infill.dedup_tolerance)."""
        return dedup_tolerance(np.exp(self.bank.theta[:, :6]))

    def _infill_context(
        self, it: IterationRecord, z_k: NDArray[np.float64], variance: NDArray[np.float64]
    ) -> InfillContext:
        z_k, variance = self._feasible(z_k, variance)
        return InfillContext(
            candidates=z_k,
            variance=variance,
            done=np.array([r.z for r in self.record.doe]).reshape(-1, 6),
            pending=np.array([z for z, _ in self._pending_items().values()]).reshape(-1, 6),
            domain=self.domain,
            bank=self.bank,
            iteration=it.index,
            extra={
                "error_estimate": self.error,
                "mixture": self._mixture,
                "trajectory_status": it.trajectory.attrs.get("status"),
            },
            dedup_tol=self._dedup_tol(),
        )

    def _feasible(
        self, z_k: NDArray[np.float64], variance: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The candidates off the failed points' neighbourhood and out of the regions the
        failure model predicts to fail (orchestrator/core/failures.py). Final transient
        failures (a node, not the point) and results of a wrong adapter do not count;
        implausible and outlier results do."""
        f = self.config.failures
        not_the_point = ("transient", REFUSED)
        failed = [r.z for r in self.record.doe if not r.ok and r.failure_class not in not_the_point]
        if not failed:
            return z_k, variance
        ok = [r.z for r in self.record.doe if r.ok]
        avoid = avoid_mask(
            z_k,
            np.array(failed),
            np.array(ok).reshape(-1, 6),
            self.domain,
            radius=f.avoid_radius,
            bandwidth=f.kde_bandwidth if f.failure_model == "kde" else None,
            threshold=f.kde_threshold,
        )
        if avoid.any():
            log.info(
                "infill: %d of %d candidates near failed points left out", avoid.sum(), avoid.size
            )
        return z_k[~avoid], variance[~avoid]

    def _select(self, it: IterationRecord) -> NDArray[np.float64]:
        """Sync: the strategy's own points (or ``infill.points_per_iteration`` of them),
        at most what the budget leaves."""
        k = self.config.infill.points_per_iteration
        room = max(self.config.stop.budget - self.calls, 0)
        return self._choose(it, k or None, room)

    def _choose(
        self, it: IterationRecord, k: int | None, room: int | None = None
    ) -> NDArray[np.float64]:
        """The strategy's pick among the candidates of ``it``: ``k`` points of its batch
        rule, or (``k`` None) as many as it picks itself; topped up with the farthest
        candidates to ``k`` (to one when ``k`` is None) when it picks fewer, so that no
        asked-for slot idles while any candidate is new at all; at most ``room``;
        re-trimmed where they lie on the trajectory."""
        t, z_k, variance = self._candidates(it)
        context = self._infill_context(it, z_k, variance)
        if k is None:
            chosen = self.strategy.select(context)
        else:
            chosen = self.strategy.select_batch(context, k)
        chosen = np.asarray(chosen).reshape(-1, 6)
        missing = (1 if k is None else k) - len(chosen)
        if missing > 0:
            chosen = np.vstack([chosen, self._farthest(context, chosen, missing)])
        return self._on_trajectory(it, t, z_k, chosen[:room])

    def _farthest(
        self, context: InfillContext, chosen: NDArray[np.float64], count: int
    ) -> NDArray[np.float64]:
        """The fallback when the strategy found fewer than asked outside the duplicate
        radius: ``count`` candidates, greedily farthest from the known points and the
        ones ``chosen`` (a study is not 'exhausted' while any candidate is new at all)."""
        known = np.vstack([context.known, chosen])
        _, z = select_farthest(context.candidates, known, self.domain, context.dedup_tol, count)
        return z

    def _progress_line(self, it: IterationRecord) -> dict[str, Any]:
        attrs = it.trajectory.attrs
        return {
            "iteration": it.index,
            "budget": self.config.stop.budget,
            "change": None if np.isinf(it.change) else it.change,
            "max_std": it.max_std.tolist(),
            "trajectory_status": attrs["status"],
            "t_end_s": float(it.trajectory.t[-1]),
            "fit_s": it.fit_s,
            "trajectory_s": it.trajectory_s,
            **{
                k: attrs[k]
                for k in (
                    "alt_mean_pct",
                    "mach_mean_pct",
                    "band_width",
                    "error_alt_pct",
                    "error_mach_pct",
                )
                if k in attrs
            },
            "stop_rule": self.config.stop.rule,
            "tolerance": self.config.stop.tolerance,
            "below": self.monitor.below,
            "patience": self.config.stop.patience,
            "predicted_stop": self._predicted_stop(),
        }

    def _predicted_stop(self) -> int | None:
        """Exact calls at which the stop rule is expected to hold (None: no trend); each
        rule forecasts from its own measure (:meth:`StopRule.forecast`)."""
        its = self.record.iterations
        return self.stop_rule.forecast(
            StopHistory(
                calls=[i.n_calls for i in its],
                changes=[i.change for i in its],
                attrs=[i.trajectory.attrs for i in its],
                below=self.monitor.below,
                budget=self.config.stop.budget,
            )
        )

    # -- drivers --------------------------------------------------------------------------
    def run(self) -> StudySummary:
        """Drive the study to its stop. A resumed study that had stopped on request (a
        signal, a Slurm time limit) or on a budget since raised continues; one that
        stopped for any other reason is finished and only summarised."""
        if self.record.stop_reason in ("stopped", "budget") and (
            self.record.stop_reason == "stopped" or self.calls < self.config.stop.budget
        ):
            self.record.stop_reason = self.record.stop_message = ""
            self._reopen_last_iteration()
        if self.record.stop_reason:
            return self.summary()
        self.record.config_json = self.config.model_dump_json()
        self.record.provenance = provenance.updated(self.record.provenance, self.record.config_json)
        if self.store is not None and self.record.iterations:  # (else the DoE's flush does)
            self.store.flush()  # this run's config and provenance, a redone iteration dropped
        try:
            if self.strategy.offline:
                decision = self._run_offline()
            elif self.config.infill.mode == "async":
                decision = self._run_async()
            else:
                decision = self._run_active()
        except _StopNow:
            left = len(self._pending_items())
            decision = StopDecision("stopped", f"stopped on request; {left} jobs left pending")
        except Cancelled:
            decision = StopDecision("stopped", "stopped on request (during a decision)")
        skipped = int(self.record.extra.get("no_new_data", 0))
        if skipped:
            decision = StopDecision(
                decision.reason,
                f"{decision.message}; {skipped} iteration(s) whose new points all failed "
                "did not count toward stagnation",
            )
        self.record.stop_reason, self.record.stop_message = decision.reason or "", decision.message
        if self.store is not None:
            self.store.flush()
        summary = self.summary()
        self._emit(
            "stopped",
            reason=summary.stop_reason,
            message=summary.stop_message,
            error_vs_reference=summary.error_vs_reference,
        )
        return summary

    def _run_offline(self) -> StopDecision:
        self._initial_doe(self.config.stop.budget, "lhs")
        it = self._fit_and_fly()
        self._append_iteration(it)
        return StopDecision("budget", f"offline DoE of {self.calls} points fitted once")

    def _decide(self, in_flight: int = 0) -> StopDecision:
        if self._stop_requested.is_set():
            return StopDecision("stopped", "stopped on request")
        width = None if self.band is None else self.band.relative_width
        state = LoopState(self.monitor, self.calls + in_flight, width, self.error)
        return decide(self.stop_rule, state, self.config.stop)

    def _run_active(self) -> StopDecision:
        self._initial_doe(self.config.infill.initial_points, "doe")
        while True:
            it = self._fit_and_fly()
            decision = self._decide()
            points = np.empty((0, 6)) if decision.stop else self._select(it)
            if not decision.stop and len(points) == 0 and not self._reevaluate:
                decision = StopDecision("exhausted", "every candidate repeats a known point")
            if decision.stop:
                self._append_iteration(it)
                return decision
            self._dispatch_infill(it, points)
            self._collect_all()

    def _run_async(self) -> StopDecision:
        """Pool filling: after the initial DoE, refit on every returned result and fill
        every idle slot with a batch point conditioned on the jobs in flight."""
        self._initial_doe(self.config.infill.initial_points, "doe")
        while True:
            it = self._fit_and_fly()
            decision = self._decide(in_flight=len(self.record.pending))
            if decision.stop:
                self._append_iteration(it)
                self._collect_all()  # paid for: keep what is running
                if self.record.pending or not self._stop_requested.is_set():
                    it = self._fit_and_fly()
                    self._append_iteration(it)
                return decision
            room = self.config.stop.budget - self.calls - len(self.record.pending)
            k = max(0, min(self.evaluator.idle_slots(), room))
            if k == 0 and room > 0 and not self.record.pending:
                # nothing in flight and no worker idle (e.g. just resumed, the workers not
                # yet reconnected): wait for a worker, this is not "exhausted"
                k = min(self._wait_for_idle_slot(), room)
                if k == 0:
                    continue  # stop requested: the next decision says so
            points = self._choose(it, k) if k else np.empty((0, 6))
            if len(points) == 0 and not self.record.pending and not self._reevaluate:
                self._append_iteration(it)
                return StopDecision("exhausted", "every candidate repeats a known point")
            self._dispatch_infill(it, points)
            self._wait_for_any()

    def _dispatch_infill(self, it: IterationRecord, points: NDArray[np.float64]) -> None:
        """Journal the iteration's infill points (after the re-evaluations of suspect
        results, within the budget), send them, then record the iteration. Sending
        before the iteration is committed to the store lets the workers start while it
        is written; the points are
        journaled before they are sent, and a kill between the two is what
        :meth:`_register` already resumes from."""
        repeats, self._reevaluate = self._reevaluate, []
        room = max(self.config.stop.budget - self.calls - len(self.record.pending), 0)
        again = np.array([z for z, _ in repeats]).reshape(-1, 6)
        points = np.vstack([again, np.asarray(points).reshape(-1, 6)])[:room]
        it.selected_z = points
        it.selected_job_ids = self._register(points, f"it{it.index:04d}", it.index + 1)
        mapping = self.record.extra.setdefault("reevaluations", {})
        for job_id, (_, original) in zip(it.selected_job_ids, repeats, strict=False):
            mapping[job_id] = original
        self._send(it.selected_job_ids)
        self._append_iteration(it)

    def _wait_for_idle_slot(self) -> int:
        """Block until the evaluator has an idle slot (its count) or a stop is requested (0)."""
        while not self._stop_requested.is_set():
            self._check_abort()
            slots = self.evaluator.idle_slots()
            if slots > 0:
                return slots
            time.sleep(0.1)
        return 0

    def _wait_for_any(self) -> None:
        """Block until at least one job returns (or nothing is in flight)."""
        while self.evaluator.pending() and not self._stop_requested.is_set():
            self._check_abort()
            results = self.evaluator.results(timeout=1.0)
            self.record_results(results)
            if results:
                return

    def _append_iteration(self, it: IterationRecord) -> None:
        self._last = it
        self.record.iterations.append(it)
        self._emit("iteration", **self._progress_line(it))
        if self.store is not None:
            self.store.commit_iterations()  # this iteration alone (docs/store.md)

    def summary(self) -> StudySummary:
        history = error_history(self.record.iterations) if self.metric is not None else None
        errors = None
        if history:
            last = history[-1]
            errors = {k: last[k] for k in ("alt_mean_pct", "mach_mean_pct", "error_pct")}
        reached = (
            calls_to_accuracy([h["calls"] for h in history], [h["error_pct"] for h in history])
            if history is not None
            else None
        )
        return StudySummary(
            strategy=self.record.strategy,
            seed=self.record.seed,
            exact_calls=self.calls,
            failed_calls=sum(not r.ok for r in self.record.doe),
            iterations=len(self.record.iterations),
            stop_reason=self.record.stop_reason,
            stop_message=self.record.stop_message,
            wall_s=time.perf_counter() - self._start,
            error_vs_reference=errors,
            error_history=history,
            calls_to_accuracy=reached,
            metric_floor=None if self.metric is None else self.metric.floor,
        )
