"""``altraj bench load``: many workers x many short no-op jobs through the real Zenoh path.

The orchestrator side is the production code (embedded router, :class:`Dispatcher`,
:class:`ZenohEvaluator`); each worker is a production :class:`altraj.worker.service.Worker`
loop with its own Zenoh client session, liveliness token and worker id, and a
no-op adapter returning y = z[:4] (so every value is checked). Everything is on
127.0.0.1.

The ``--workers`` workers run in ``--processes`` processes (default 8, i.e. 8
sessions per process for 64 workers): on a 2-vCPU machine 64 interpreters would
mostly measure process start-up and memory, while what is under test is 64
independent Zenoh sessions (64 links, leases, tokens, held pulls) against one
dispatcher. ``--processes 64`` gives one process per worker.

The clock starts when every worker is live and the jobs are submitted, and stops
at the last result. The run fails (exit 1) unless every job came back exactly
once with the right value: 0 lost, 0 duplicated.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import signal
import socket
import sys
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from altraj.bench.timing import machine
from altraj.common.session import client_transport, open_session, router_transport
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.evaluator import EvaluationResult
from altraj.orchestrator.zenoh_evaluator import ZenohEvaluator
from altraj.worker.service import WORKER_LEASE_MS, Worker, WorkerOptions

STUDY = "load"
LIVE_TIMEOUT_S = 120.0


class NoopAdapter:
    """Returns y = z[:4] at once."""

    name = "noop"

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        return np.asarray(z[:4], dtype=float)

    def close(self) -> None:
        """Nothing to release."""


@dataclass
class LoadReport:
    """What one load run measured."""

    workers: int
    processes: int
    jobs: int
    seconds: float
    jobs_per_s: float
    lost: int
    duplicated: int
    wrong_values: int
    requeued: int
    rejected: int
    jobs_per_worker_min: int
    jobs_per_worker_max: int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=int, default=64, help="worker sessions (default 64)")
    parser.add_argument("--jobs", type=int, default=10_000, help="no-op jobs (default 10000)")
    parser.add_argument(
        "--processes", type=int, default=8, help="processes the workers run in (default 8)"
    )
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after [s]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    if args.workers < 1 or args.jobs < 1 or not 1 <= args.processes <= args.workers:
        raise SystemExit(
            "altraj bench load: need workers >= 1, jobs >= 1, 1 <= processes <= workers"
        )
    report = measure(args.workers, args.jobs, args.processes, args.timeout)
    ok = report.lost == report.duplicated == report.wrong_values == 0
    if args.json:
        print(json.dumps({"machine": machine(), "ok": ok, **asdict(report)}))
    else:
        _print(report, ok)
    return 0 if ok else 1


def measure(workers: int, jobs: int, processes: int, timeout: float) -> LoadReport:
    """One run: serve ``jobs`` jobs to ``workers`` workers; the counts and the time."""
    endpoint = _free_endpoint()
    session = open_session(router_transport((endpoint,)))
    recorded: Counter[str] = Counter()
    dispatcher = Dispatcher(
        session,
        STUDY,
        record=lambda results: recorded.update(r.job_id for r in results),
        config=DispatcherConfig(lease_s=60.0, hold_s=5.0),
    )
    evaluator = ZenohEvaluator(dispatcher)
    children: list[multiprocessing.process.BaseProcess] = []
    try:
        dispatcher.start()
        children = _start_workers(endpoint, workers, processes)
        _wait_live(dispatcher, workers)
        start = time.perf_counter()
        for i in range(jobs):
            evaluator.submit(f"j{i}", np.array([i, 1.0, 2.0, 3.0, 0.0, 0.0]))
        returned = _collect(evaluator, time.monotonic() + timeout)
        seconds = time.perf_counter() - start
        status = dispatcher.snapshot()
    finally:
        evaluator.close()  # answers the held pulls at once
        _stop_workers(children)
        session.close()
    per_worker = Counter(r.worker for r in returned)
    ids = Counter(r.job_id for r in returned)
    return LoadReport(
        workers=workers,
        processes=processes,
        jobs=jobs,
        seconds=round(seconds, 3),
        jobs_per_s=round(len(ids) / seconds, 1),
        lost=jobs - len(ids),
        duplicated=sum(n - 1 for n in ids.values()) + sum(n - 1 for n in recorded.values()),
        wrong_values=sum(not _right(r) for r in returned),
        requeued=status.requeued,
        rejected=status.rejected,
        jobs_per_worker_min=min(per_worker.values(), default=0),
        jobs_per_worker_max=max(per_worker.values(), default=0),
    )


def _right(result: EvaluationResult) -> bool:
    return result.y is not None and bool(np.array_equal(result.y, result.z[:4]))


def _collect(evaluator: ZenohEvaluator, deadline: float) -> list[EvaluationResult]:
    returned: list[EvaluationResult] = []
    while evaluator.pending() and time.monotonic() < deadline:
        returned.extend(evaluator.results(timeout=0.2))
    return returned


def _wait_live(dispatcher: Dispatcher, workers: int) -> None:
    deadline = time.monotonic() + LIVE_TIMEOUT_S
    while len(dispatcher.snapshot().workers) < workers:
        if time.monotonic() > deadline:
            raise SystemExit(
                f"altraj bench load: {workers} workers not live after {LIVE_TIMEOUT_S} s"
            )
        time.sleep(0.1)


def _start_workers(
    endpoint: str, workers: int, processes: int
) -> list[multiprocessing.process.BaseProcess]:
    """``processes`` spawned processes sharing ``workers`` worker ids round-robin."""
    context = multiprocessing.get_context("spawn")  # never fork a process with a session
    children = []
    for p in range(processes):
        ids = [f"load-{i}" for i in range(p, workers, processes)]
        child = context.Process(target=_worker_process, args=(endpoint, ids), daemon=True)
        child.start()
        children.append(child)
    return children


def _stop_workers(children: list[multiprocessing.process.BaseProcess]) -> None:
    """SIGTERM (each worker finishes its pull and exits), then SIGKILL what is left."""
    for child in children:
        if child.is_alive():
            child.terminate()
    for child in children:
        child.join(30)
        if child.is_alive():
            child.kill()
            child.join(5)


def _worker_process(endpoint: str, worker_ids: list[str]) -> None:
    """One process: a Worker loop per id, each on its own session, until SIGTERM."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda _signum, _frame: stop.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides
    transport = client_transport((endpoint,), lease_ms=WORKER_LEASE_MS)
    sessions = [open_session(transport) for _ in worker_ids]
    try:
        threads = [
            threading.Thread(
                target=Worker(
                    session,
                    WorkerOptions(study=STUDY, transport=transport, worker_id=worker_id),
                    NoopAdapter(),
                    stop,
                ).run,
                name=worker_id,
            )
            for session, worker_id in zip(sessions, worker_ids, strict=True)
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        for session in sessions:
            session.close()


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _print(report: LoadReport, ok: bool) -> None:
    info: dict[str, Any] = machine()
    print(
        f"{report.workers} workers in {report.processes} processes x {report.jobs} no-op jobs "
        f"on 127.0.0.1 ({info['cpus']} CPUs, Python {info['python']}, {info['date']})",
        file=sys.stdout,
    )
    print(f"  {report.seconds:.2f} s, {report.jobs_per_s:.0f} jobs/s")
    print(
        f"  lost {report.lost}, duplicated {report.duplicated}, wrong values "
        f"{report.wrong_values}, requeued {report.requeued}, rejected {report.rejected}"
    )
    print(f"  jobs per worker: {report.jobs_per_worker_min}-{report.jobs_per_worker_max}")
    print("  OK" if ok else "  FAILED: jobs lost, duplicated or wrong")
