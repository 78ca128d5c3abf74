"""A small test orchestrator: embedded router, one dispatcher per study, in-memory record.

Prints ``READY`` on stdout once serving, submits ``--jobs`` jobs per study through
:class:`ZenohEvaluator`, collects the results, keeps serving ``--linger`` seconds
more (for late results), then writes a JSON summary to ``--out``.
Job i of study s has z = (i + 1, s, 0, 0, 0, 0); ``--bad`` makes job 0 raise
in the fake adapter (z0 = -1).

``--journal PATH`` makes each ``record`` call one journal append (one fsync, one
``batch`` number on its lines) of the results it is given; ``--record-delay S``
sleeps S before each append (a slow disk: results arriving meanwhile wait for the
next call); ``--kill-after-records K`` SIGKILLs the process right after the K-th
append, before any of its results is acknowledged; ``--fail-records K`` makes the
first K record calls raise OSError (a full disk) before journaling anything;
``--skip-journaled`` leaves
out the jobs whose results the journal already holds (a restart).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from altraj.common.session import open_session, router_transport
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.evaluator import EvaluationResult
from altraj.orchestrator.journal import Journal, read_journal
from altraj.orchestrator.zenoh_evaluator import ZenohEvaluator


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--listen", required=True)
    p.add_argument("--study", action="append", required=True)
    p.add_argument("--jobs", type=int, default=10)
    p.add_argument("--lease-s", type=float, default=30.0)
    p.add_argument("--hold-s", type=float, default=0.3)
    p.add_argument("--max-attempts", type=int, default=3)
    p.add_argument("--reconnect-grace", type=float, default=0.5)
    p.add_argument("--linger", type=float, default=0.0)
    p.add_argument("--timeout", type=float, default=30.0)
    p.add_argument("--bad", action="store_true")
    p.add_argument("--journal", type=Path)
    p.add_argument("--record-delay", type=float, default=0.0)
    p.add_argument("--kill-after-records", type=int, default=0)
    p.add_argument("--fail-records", type=int, default=0)
    p.add_argument("--skip-journaled", action="store_true")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, stream=sys.stderr)
    config = DispatcherConfig(
        lease_s=args.lease_s,
        hold_s=args.hold_s,
        max_attempts=args.max_attempts,
        reconnect_grace_s=args.reconnect_grace,
    )
    session = open_session(router_transport((args.listen,)))
    recorded: dict[str, list[EvaluationResult]] = {s: [] for s in args.study}
    journaled = set()
    if args.skip_journaled and args.journal is not None and args.journal.exists():
        journaled = {(e["study"], e["job_id"]) for e in read_journal(args.journal)}
    journal = None if args.journal is None else Journal(args.journal)
    batches: dict[str, list[int]] = {s: [] for s in args.study}  # results per record call
    appends = [0]
    failed_records = [0]

    def recorder(study: str) -> Callable[[Sequence[EvaluationResult]], None]:
        def record(results: Sequence[EvaluationResult]) -> None:
            if failed_records[0] < args.fail_records:
                failed_records[0] += 1
                raise OSError(28, "No space left on device (injected)")
            if journal is not None:
                time.sleep(args.record_delay)
                appends[0] += 1
                batch = appends[0]
                journal.append(
                    *(
                        {"event": "finished", "study": study, "job_id": r.job_id, "batch": batch}
                        for r in results
                    )
                )
                if batch == args.kill_after_records:  # journaled, not acknowledged
                    os.kill(os.getpid(), signal.SIGKILL)
            batches[study].append(len(results))
            recorded[study].extend(results)

        return record

    evaluators = {
        s: ZenohEvaluator(Dispatcher(session, s, record=recorder(s), config=config))
        for s in args.study
    }
    returned: dict[str, list[EvaluationResult]] = {s: [] for s in args.study}
    try:
        for k, ev in enumerate(evaluators.values()):
            for i in range(args.jobs):
                if (ev.dispatcher.keys.study, f"j{i}") in journaled:
                    continue
                z0 = -1.0 if (args.bad and i == 0) else i + 1.0
                ev.submit(f"j{i}", np.array([z0, k, 0, 0, 0, 0], dtype=float))
            ev.dispatcher.start()
        print("READY", flush=True)
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline and any(ev.pending() for ev in evaluators.values()):
            for study, ev in evaluators.items():
                returned[study].extend(ev.results(timeout=0.05))
        time.sleep(args.linger)
        summary = {
            study: {
                "returned": [_row(r) for r in returned[study]],
                "recorded_counts": Counter(r.job_id for r in recorded[study]),
                "pending": ev.pending(),
                "status": ev.dispatcher.snapshot().model_dump(),
                "rejections": [vars(r) for r in ev.dispatcher.rejections],
                "record_batches": batches[study],
                "failed_records": failed_records[0],
            }
            for study, ev in evaluators.items()
        }
    finally:
        for ev in evaluators.values():
            ev.close()
        session.close()
    with open(args.out, "w") as fh:
        json.dump(summary, fh)
    return 0


def _row(r: EvaluationResult) -> dict[str, object]:
    return {
        "job_id": r.job_id,
        "z": r.z.tolist(),
        "y": None if r.y is None else r.y.tolist(),
        "worker": r.worker,
        "attempt": r.attempt,
        "failure_class": r.failure_class,
        "message": r.message,
        "log_tail": r.log_tail,
    }


if __name__ == "__main__":
    raise SystemExit(main())
