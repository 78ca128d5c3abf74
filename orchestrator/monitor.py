"""``altraj monitor``: watch one study's progress and status from any machine.

Subscribes to ``altraj/<study>/progress`` and queries ``altraj/<study>/status``
(at start and every ``--every`` seconds, since progress may be lost). Draws a
small live view redrawn in place, or with ``--json`` prints one JSON line per
message received (status snapshots and progress events, as on the wire).
Exits on Ctrl-C / SIGTERM, or after a progress event ``finished``.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time
from collections import deque
from typing import Any

import zenoh

from altraj.common.keys import StudyKeys
from altraj.common.messages import MessageError, Progress, Status, decode
from altraj.common.session import (
    StopOnSignals,
    add_transport_arguments,
    connect_timeout_from_args,
    open_until,
    transport_from_args,
)

STATUS_TIMEOUT_S = 2.0
CONNECT_TIMEOUT_S = 10.0  # default --connect-timeout: a monitor is interactive
RATE_WINDOW_S = 300.0  # calls per minute over the last five minutes


class View:
    """What the terminal view shows, updated from status snapshots and progress events."""

    def __init__(self, study: str) -> None:
        self.study = study
        self.status: Status | None = None
        self.last_event = ""
        self.iteration: dict[str, Any] = {}
        self.done_times: deque[float] = deque()

    def on_status(self, status: Status) -> None:
        self.status = status
        self.iteration.update({k: v for k, v in status.study_status.items() if v is not None})

    def on_progress(self, event: Progress) -> None:
        self.last_event = f"{event.event} {json.dumps(event.data, sort_keys=True)}"[:120]
        if event.event == "job" and event.data.get("state") in ("done", "failed"):
            self.done_times.append(event.time)
        elif event.event == "iteration":
            self.iteration.update(event.data)
        while self.done_times and self.done_times[0] < time.time() - RATE_WINDOW_S:
            self.done_times.popleft()

    def calls_per_minute(self) -> float:
        if len(self.done_times) < 2:
            return 0.0
        span = max(self.done_times[-1] - self.done_times[0], 1e-9)
        return 60.0 * (len(self.done_times) - 1) / span

    def lines(self) -> list[str]:
        it = self.iteration
        out = [
            f"study {self.study}   iteration {it.get('iteration', '-')}"
            f"   state {it.get('state', '-')}"
        ]
        if self.status is not None:
            d = self.status.dispatcher
            idle = sum(w.job_id is None for w in d.workers)
            out.append(
                f"calls  done {d.done}  running {d.running}  queued {d.queued}  failed {d.failed}"
                f"  requeued {d.requeued}  rejected {d.rejected}{'  PAUSED' if d.paused else ''}"
            )
            out.append(f"workers live {len(d.workers)}  idle {idle}")
        rate = self.calls_per_minute()
        calls, budget = it.get("calls_done"), it.get("calls_budget")
        eta = "-"
        if rate > 0 and isinstance(calls, int | float) and isinstance(budget, int | float):
            eta = f"{max(0.0, budget - calls) / rate:.1f} min"
        out.append(
            f"trajectory change {_fmt(it.get('trajectory_change'))}"
            f"   max std {_fmt(it.get('max_std'))}"
            f"   calls/min {rate:.1f}   ETA to budget {eta}"
        )
        out.append(f"last event: {self.last_event or '-'}")
        return out


def _fmt(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, int | float) else "-"


def query_status(session: zenoh.Session, keys: StudyKeys) -> Status | None:
    """The current snapshot, or None when no orchestrator answers."""
    for reply in session.get(keys.status, timeout=STATUS_TIMEOUT_S):
        if reply.ok is not None:
            try:
                return decode(Status, reply.ok.payload.to_bytes())
            except MessageError:
                return None
    return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``altraj monitor``."""
    parser.add_argument("--study", required=True, help="study name")
    parser.add_argument("--json", action="store_true", help="one JSON line per message")
    parser.add_argument("--every", type=float, default=2.0, metavar="S", help="status period [s]")
    parser.add_argument("--once", action="store_true", help="print the status once and exit")
    add_transport_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """``altraj monitor``: returns 0 on a clean exit, 1 if ``--once`` found no orchestrator."""
    keys = StudyKeys(args.study)
    events: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    transport = transport_from_args(args, mode="client")
    timeout = connect_timeout_from_args(args, CONNECT_TIMEOUT_S)
    signals = StopOnSignals().install()
    try:
        session = open_until(transport, signals.stop, timeout)
        if session is None:
            return 130  # stopped while waiting for the router
        return _watch(args, keys, session, events, signals.stop)
    finally:
        signals.restore()


def _watch(
    args: argparse.Namespace,
    keys: StudyKeys,
    session: zenoh.Session,
    events: queue.SimpleQueue[bytes],
    stop: threading.Event,
) -> int:
    """Show the study's status and progress until stopped (or once)."""
    subscriber = session.declare_subscriber(
        keys.progress, lambda s: events.put(s.payload.to_bytes())
    )
    view = View(args.study)
    try:
        if args.once:
            status = query_status(session, keys)
            _emit(args, view, status)
            return 0 if status is not None else 1
        next_status = 0.0
        while not stop.is_set():
            if time.monotonic() >= next_status:
                _emit(args, view, query_status(session, keys))
                next_status = time.monotonic() + args.every
            try:
                event = decode(Progress, events.get(timeout=0.2))
            except queue.Empty:
                continue
            except MessageError as exc:
                print(f"ignored bad progress message: {exc.reason}", file=sys.stderr)
                continue
            _emit(args, view, event)
            if event.event == "finished":
                break
    finally:
        subscriber.undeclare()
        session.close()
    return 0


def _emit(args: argparse.Namespace, view: View, message: Status | Progress | None) -> None:
    if message is None:
        if args.json:
            return
    elif isinstance(message, Status):
        view.on_status(message)
    else:
        view.on_progress(message)
    if args.json:
        sys.stdout.write(message.model_dump_json() + "\n")  # type: ignore[union-attr]
    else:
        lines = (
            view.lines()
            if message is not None
            else [f"study {view.study}: no orchestrator answers"]
        )
        sys.stdout.write("\x1b[H\x1b[J" + "\n".join(lines) + "\n")
    sys.stdout.flush()
