"""``altraj monitor``: watch one study's progress and status from any machine.

Subscribes to ``altraj/<study>/progress`` and queries ``altraj/<study>/status``
(at start and every ``--every`` seconds, since progress may be lost). Draws a
small live view redrawn in place, or with ``--json`` prints one JSON line per
message received (status snapshots and progress events, as on the wire).
Exits on Ctrl-C / SIGTERM, or after a progress event ``finished`` (having drawn the
finished study). The view fits 100 columns: the dispatcher's job counters, the GPs'
largest standard deviation per output, the stop rule's progress, the rate of exact
calls and the ETA to the stop the rule's trend predicts and to the budget.
"""

from __future__ import annotations

import argparse
import math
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


WIDTH = 100  # columns of the view
STD_LABELS = ("CD", "CL", "Cm", "mdot")  # the outputs, in the order of max_std
STD_UNITS = ("", "", "", " kg/s")


class View:
    """What the terminal view shows, updated from status snapshots and progress events.

    Status snapshots are the truth when they arrive (every ``--every`` s); progress
    events (which may be lost) keep the view current in between and give the final
    frame: after ``stopped`` / ``finished`` the view shows the study's end."""

    def __init__(self, study: str) -> None:
        self.study = study
        self.status: Status | None = None
        self.status_time: float | None = None
        self.last_event = ""
        self.iteration: dict[str, Any] = {}
        self.done_times: deque[float] = deque()
        self.finished: dict[str, Any] | None = None

    def on_status(self, status: Status) -> None:
        self.status = status
        self.status_time = status.time
        self.iteration.update({k: v for k, v in status.study_status.items() if v is not None})

    def on_progress(self, event: Progress) -> None:
        self.last_event = describe_event(event)
        data = event.data
        if event.event == "job" and data.get("state") in ("done", "failed"):
            self.done_times.append(event.time)
        elif event.event == "iteration":
            self.iteration.update(data)
            self.iteration["trajectory_change"] = data.get("change")
        if isinstance(data.get("calls"), int):
            self.iteration["calls_done"] = data["calls"]  # every study event carries it
        if event.event in ("stopped", "finished"):
            self.finished = {**(self.finished or {}), **data}
            self.iteration["state"] = "finished" if event.event == "finished" else "stopping"
            self.iteration["stop_reason"] = data.get("reason") or self.iteration.get("stop_reason")
        while self.done_times and self.done_times[0] < time.time() - RATE_WINDOW_S:
            self.done_times.popleft()

    def calls_per_minute(self) -> float:
        if len(self.done_times) < 2:
            return 0.0
        span = max(self.done_times[-1] - self.done_times[0], 1e-9)
        return 60.0 * (len(self.done_times) - 1) / span

    def lines(self) -> list[str]:
        it = self.iteration
        calls, budget = it.get("calls_done"), it.get("calls_budget") or it.get("budget")
        of_budget = f" of {budget}" if isinstance(budget, int) else ""
        state = it.get("state", "-")
        if it.get("stop_reason") and state != "running":
            state = f"{state} ({it['stop_reason']})"
        mode = " ".join(str(it[k]) for k in ("mode", "strategy") if it.get(k))
        out = [
            f"study {self.study}   {state}   iteration {it.get('iteration', '-')}"
            + (f" ({mode})" if mode else "")
            + f"   exact calls {calls if calls is not None else '-'}{of_budget}"
        ]
        if self.status is not None:
            d = self.status.dispatcher
            idle = sum(w.job_id is None for w in d.workers)
            when = time.strftime("%H:%M:%S", time.localtime(self.status_time or time.time()))
            out.append(
                f"jobs     done {d.done}  running {d.running}  queued {d.queued}  "
                f"failed {d.failed}  requeued {d.requeued}  rejected {d.rejected}"
                f"{f'  revoked {d.revoked}' if d.revoked else ''}"
                f"{'  PAUSED' if d.paused else ''}   (status {when})"
            )
            out.append(f"workers  {len(d.workers)} live, {idle} idle")
        out.append("max std  " + format_std(it.get("max_std")))
        out.append("stop     " + format_stop(it))
        out.append("rate     " + self.format_eta(calls, budget, it.get("predicted_stop")))
        if self.finished is not None:
            out += format_result(self.finished)
        out.append(f"last     {self.last_event or '-'}")
        return [line[:WIDTH] for line in out]

    def format_eta(self, calls: Any, budget: Any, predicted: Any) -> str:
        rate = self.calls_per_minute()
        text = f"{rate:.3g} calls/min" if rate > 0 else "- calls/min"
        if self.finished is not None or not isinstance(calls, int):
            return text
        for label, target in (("predicted stop", predicted), ("budget", budget)):
            if isinstance(target, int):
                eta = _duration(60.0 * max(0, target - calls) / rate) if rate > 0 else "-"
                text += f"   ETA {label} ({target} calls) {eta}"
        return text


def _fmt(value: Any, digits: int = 2) -> str:
    """A number with ``digits`` significant digits ("-" when unknown)."""
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        return "-"
    if value != 0 and not 1e-3 <= abs(value) < 1e4:
        return f"{value:.{digits - 1}e}"
    return f"{value:#.{digits}g}".rstrip(".")


def _duration(seconds: float) -> str:
    """``42 s``, ``3.5 min``, ``2.1 h``: two significant digits in a readable unit."""
    if seconds < 60:
        return f"{_fmt(seconds)} s"
    if seconds < 3600:
        return f"{_fmt(seconds / 60)} min"
    return f"{_fmt(seconds / 3600)} h"


def format_std(max_std: Any) -> str:
    """``CD 2.7e-04  CL 1.9e-04  Cm 2.8e-05  mdot 0.51 kg/s`` (the GPs' largest
    standard deviation along the surrogate trajectory, per output)."""
    if not isinstance(max_std, list) or not max_std:
        return "-"
    labels = [*STD_LABELS, *(f"y{k}" for k in range(len(STD_LABELS), len(max_std)))]
    units = [*STD_UNITS, *([""] * len(max_std))]
    return "  ".join(
        f"{label} {_fmt(v)}{unit}" for label, v, unit in zip(labels, max_std, units, strict=False)
    )


def format_stop(it: dict[str, Any]) -> str:
    """The stop rule's progress: change against tolerance, patience count, budget rule."""
    rule = it.get("stop_rule")
    change = f"change {_fmt(it.get('trajectory_change'))}"
    if rule is None:
        return change
    if rule == "budget":
        return f"{change}   rule: budget only"
    tol = f" (tolerance {_fmt(it.get('tolerance'), 1)}"
    below = (
        f", {it.get('below', 0)} of {it.get('patience', '-')} below)" if "patience" in it else ")"
    )
    band = f"   band width {_fmt(it['band_width'])}" if "band_width" in it else ""
    return f"{change}{tol}{below}{band}   rule: {rule}"


def format_result(data: dict[str, Any]) -> list[str]:
    """The finished study: why it stopped and, when known, its error."""
    lines = ["result   " + str(data.get("message") or data.get("reason") or "finished")]
    err = data.get("error_vs_reference")
    if isinstance(err, dict):
        lines.append(
            f"error    altitude {_fmt(err.get('alt_mean_pct'), 3)} %, "
            f"Mach {_fmt(err.get('mach_mean_pct'), 3)} % (mean relative, vs the direct reference)"
        )
    return lines


def describe_event(event: Progress) -> str:
    """A progress event as one readable line (time, what happened)."""
    d = event.data
    when = time.strftime("%H:%M:%S", time.localtime(event.time))
    kind = event.event
    if kind == "job":
        what = f"job {d.get('job_id')} {d.get('state')}"
        if d.get("worker_id"):
            what += f" on {d['worker_id']}"
        if d.get("attempt", 1) != 1:
            what += f" (attempt {d['attempt']})"
        if d.get("reason") or d.get("message"):
            what += f": {d.get('reason') or d.get('message')}"
    elif kind in ("job_finished", "job_failed"):
        state = "finished" if kind == "job_finished" else f"failed ({d.get('failure_class')})"
        what = f"job {d.get('job_id')} {state}, {d.get('calls')} exact calls"
        if kind == "job_failed" and d.get("message"):
            what += f": {d['message']}"
    elif kind == "iteration":
        what = f"iteration {d.get('iteration')}: {d.get('calls')} exact calls"
        what += f", change {_fmt(d.get('change'))}"
    elif kind == "worker":
        what = f"worker {d.get('worker_id')} {d.get('state')}"
    elif kind == "rejected":
        what = f"result of job {d.get('job_id')} from {d.get('worker_id')} rejected: "
        what += str(d.get("reason"))
    elif kind in ("stopped", "finished"):
        what = f"study {kind}: {d.get('reason') or '-'}"
    else:
        what = f"{kind} " + " ".join(f"{k}={v}" for k, v in sorted(d.items()))
    return " ".join(f"{when} {what}".split())[: WIDTH - 9]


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
