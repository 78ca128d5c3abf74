"""The orchestrator service: a study served to a Zenoh worker pool.

Wires the pieces: an embedded Zenoh router session, the :class:`Dispatcher`
(job queue, leases, queryables), the :class:`ZenohEvaluator` the study loop
talks to, the store whose journal makes each result durable before the worker
is acknowledged, and progress published on ``altraj/<study>/progress``.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from altraj.common.session import TransportConfig, open_session
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.store import StudyStore, TrajectoryArrays
from altraj.orchestrator.study import Study, StudySummary, new_record
from altraj.orchestrator.zenoh_evaluator import ZenohEvaluator

log = logging.getLogger("altraj.orchestrator")


def open_store(path: Path, config: StudyConfig, study: str, resume: bool) -> StudyStore:
    """A new store, or (``resume``) the existing one with its journal merged."""
    if resume:
        return StudyStore.resume(path)
    return StudyStore.create(path, new_record(config, study))


def serve_study(
    config: StudyConfig,
    study_name: str,
    store: StudyStore,
    transport: TransportConfig,
    *,
    dispatcher_config: DispatcherConfig | None = None,
    queue_allowance: int = 0,
    reference: TrajectoryArrays | None = None,
    on_progress: Callable[[dict[str, Any]], None] | None = None,
    on_ready: Callable[[Study], None] | None = None,
    adapter: str = "",
) -> StudySummary:
    """Run ``config``'s study on whatever workers join ``transport``; returns its summary.

    SIGTERM / SIGINT ask the study to stop (jobs in flight are still collected);
    a ``stop`` on the control key does the same. ``on_ready(study)`` is called once
    the dispatcher serves (e.g. to start a watchdog that may ``study.abort(...)``).
    ``adapter`` is the identity the study declares (docs/adapters.md): workers with
    another refuse to join, results computed by another are not data.
    """
    with ExitStack() as stack:
        session = open_session(transport)
        stack.callback(session.close)
        holder: dict[str, Study] = {}
        dispatcher = Dispatcher(
            session,
            study_name,
            record=lambda results: holder["study"].record_results(results),
            status=lambda: holder["study"].status(),
            on_control={"stop": lambda: holder["study"].request_stop()},
            config=dispatcher_config,
            on_lease=store.leased_many,
        )
        evaluator = ZenohEvaluator(dispatcher, queue_allowance=queue_allowance)
        stack.callback(evaluator.close)

        def publish(event: dict[str, Any]) -> None:
            dispatcher.publish_progress(event)
            if on_progress is not None:
                on_progress(event)

        study = Study(
            config,
            evaluator,
            store=store,
            reference=reference,
            on_progress=publish,
            adapter=adapter,
        )
        holder["study"] = study
        for job_id, (z, _) in store.record.pending.items():  # resume: same ids and leases,
            evaluator.submit(job_id, z, store.record.leases.get(job_id))  # before any pull
        dispatcher.start()
        _stop_on_signals(study)
        if on_ready is not None:
            on_ready(study)
        summary = study.run()
        dispatcher.announce_finished(summary.stop_reason)
        return summary


def _stop_on_signals(study: Study) -> None:
    if threading.current_thread() is not threading.main_thread():
        return

    def handle(signum: int, _frame: object) -> None:
        if study.stop_requested:
            study.abort(
                "stopped again: the jobs in flight stay pending in the store "
                "(--resume sends them again)"
            )
            return
        log.warning(
            "signal %d: stopping after the jobs in flight (signal again to stop now)", signum
        )
        study.request_stop()
        study.interrupt_decision()  # a fit or integration in progress ends now

    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, handle)
