"""``altraj worker``: pull jobs of one study over Zenoh, evaluate them, return results.

One worker process holds one Zenoh client session, one liveliness token
``altraj/<study>/workers/<id>`` and one adapter. Its loop: pull a job (a get on
the jobs key), evaluate it, send the result by a get on the results key until
the orchestrator acknowledges it (retrying with backoff, across orchestrator
restarts), asking for the next job in the same round trip. A bad job never kills
the worker: an :class:`AdapterFailure` is returned as a classified failure, any
other exception as a ``permanent`` one with the traceback tail. A job whose lease
the orchestrator revokes (it was recorded finished under another lease) is
cancelled (altraj.worker.lease_watch): a process adapter's child is killed, an
in-process adapter's result is discarded when its call returns; nothing is sent.

Signals: the first SIGTERM/SIGINT finishes the current job, sends its result and
exits; a second one abandons the job (the token disappears, the orchestrator
re-queues it). ``--drain`` exits once an orchestrator answers that it has no job to
give (it waits for the study to be served first); without ``--stay`` the worker exits
when the study's end is put on ``altraj/<study>/finished`` (not after a stop on request, which
``--resume`` may continue). One line on stderr on connect and on exit (``--quiet``:
none); ``-v`` logs one line per job.
``--processes N`` runs N independent worker processes (altraj.worker.pool).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, NamedTuple

import numpy as np
import zenoh

from altraj.common.errors import UserError
from altraj.common.keys import StudyKeys, check_name
from altraj.common.messages import (
    MAX_LOG_TAIL_CHARS,
    MAX_MESSAGE_CHARS,
    Ack,
    Failure,
    Finished,
    Job,
    JobRequest,
    MessageError,
    NoJob,
    Status,
    decode,
    decode_job_reply,
    json_object,
    result_json,
)
from altraj.common.session import (
    TransportConfig,
    add_transport_arguments,
    connect_timeout_from_args,
    open_until,
    transport_from_args,
    undeclare,
)
from altraj.worker.adapters.base import (
    Adapter,
    AdapterFailure,
    FailureClass,
    JobCancelled,
    split_output,
)
from altraj.worker.adapters.isolated import IsolatedAdapter
from altraj.worker.adapters.spec import (
    AdapterSpec,
    add_adapter_arguments,
    spec_from_args,
)
from altraj.worker.lease_watch import LEASE_CHECK_S, LeaseWatch

log = logging.getLogger("altraj.worker")

WORKER_LEASE_MS = 2000  # Zenoh link lease: a frozen worker is noticed in about 1.6 s
PULL_TIMEOUT_S = 10.0  # far above the orchestrator's hold time
RESULT_TIMEOUT_S = 10.0
BACKOFF_MIN_S, BACKOFF_MAX_S = 0.05, 2.0
CONNECT_TIMEOUT_S = 600.0  # default --connect-timeout: the router may start after the workers
STATUS_RETRY_S = 0.5  # while the orchestrator's study is not up yet


class AdapterMismatch(UserError):
    """The study declares another adapter than this worker's."""


class Abandon(BaseException):  # a second stop signal, not an error
    """Raised in the main thread by a second stop signal: give up the current job."""


@dataclass(frozen=True)
class WorkerOptions:
    """Everything one worker process needs (picklable, for ``spawn``)."""

    study: str
    transport: TransportConfig
    adapter: str = "representative"
    adapter_options: dict[str, Any] = field(default_factory=dict)
    worker_id: str = ""
    drain: bool = False
    connect_timeout_s: float | None = CONNECT_TIMEOUT_S
    stay: bool = False  # keep serving after the study finishes (the next study, a resume)
    quiet: bool = False  # no line on connect and exit
    adapter_base_dir: str = ""  # where relative adapter option paths are taken from
    cores_per_job: int = 1
    job_timeout_s: float | None = None  # in-process adapters run in a killable child
    lease_check_s: float = LEASE_CHECK_S  # while a job runs, its lease is checked this often

    @property
    def spec(self) -> AdapterSpec:
        base = Path(self.adapter_base_dir) if self.adapter_base_dir else Path.cwd()
        return AdapterSpec(self.adapter, dict(self.adapter_options), base)

    def __post_init__(self) -> None:
        StudyKeys(self.study)
        if self.worker_id:
            check_name("worker", self.worker_id)


def default_worker_id() -> str:
    """``<host>-<pid>``, reduced to the characters a key chunk allows."""
    host = "".join(c if c.isalnum() or c in "_.-" else "-" for c in socket.gethostname())
    return f"{host or 'worker'}-{os.getpid()}"


def build_adapter(
    spec: AdapterSpec, *, cores: int = 1, job_timeout_s: float | None = None, worker_id: str = ""
) -> Adapter:
    """A worker's adapter, its factory given the context it declares; with a job
    timeout, an in-process adapter runs in a child process killed at the timeout (the
    command adapter has its own ``timeout_s``, which kills the solver's process group)."""
    context = {"base_dir": spec.base_dir, "cores": cores, "worker_id": worker_id}
    if job_timeout_s is None or spec.name == "command":
        return spec.build(**context)
    probe = spec.build(**context)  # check the options here: a mistake is one line now
    has_vehicle_hook = callable(getattr(probe, "use_vehicle", None))
    probe.close()
    adapter = IsolatedAdapter(spec.name, spec.options, context, timeout_s=job_timeout_s)
    if has_vehicle_hook:
        adapter.forward_vehicle_hook()
    return adapter


def check_job_limits(cores: int, timeout_s: float | None) -> None:
    """``--cores-per-job`` and ``--job-timeout`` values, or a one-line UserError."""
    if cores < 1:
        raise UserError(f"--cores-per-job must be at least 1, got {cores}")
    if timeout_s is not None and not (timeout_s > 0 and np.isfinite(timeout_s)):
        raise UserError(f"--job-timeout must be a finite number of seconds > 0, got {timeout_s}")


class _StopSignals:
    """First signal: stop after the current job. Second: abandon it."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.closing = False  # set while the session closes: further signals are moot
        self._previous: dict[int, Any] = {}

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGTERM, signal.SIGINT):
            self._previous[signum] = signal.signal(signum, self._handle)

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.closing:
            return
        if self.stop.is_set():
            raise Abandon(signal.Signals(signum).name)
        log.info("%s: finishing the current job, then exiting", signal.Signals(signum).name)
        self.stop.set()


class Worker:
    """The pull-evaluate-ack loop of one worker on an open session."""

    def __init__(
        self,
        session: zenoh.Session,
        options: WorkerOptions,
        adapter: Adapter,
        stop: threading.Event,
    ) -> None:
        self.session = session
        self.options = options
        self.keys = StudyKeys(options.study)
        self.worker_id = check_name("worker", options.worker_id or default_worker_id())
        self.adapter = adapter
        self.stop = stop
        self.adapter_id = options.spec.identity
        self.capabilities: dict[str, str | int | float | bool] = {
            "adapter": getattr(adapter, "name", options.adapter),
            "adapter_id": self.adapter_id,
            "host": socket.gethostname(),
            "pid": os.getpid(),
        }
        self._capabilities_json = json_object(self.capabilities)  # in every Result
        self.jobs_done = 0
        self.jobs_cancelled = 0
        self._watch: LeaseWatch | None = None
        self._adapter_checked = False
        self.finished_reason = ""  # set when the study's end arrives on the finished key

    def run(self) -> int:
        """Serve jobs until stopped (or, with drain, until no job is given); returns 0.
        Raises :class:`~altraj.common.vehicle.VehicleMismatch` (one line) if the adapter
        models another vehicle than the study's."""
        if not self._bind_vehicle():
            return 0
        token = self.session.liveliness().declare_token(self.keys.worker(self.worker_id))
        self._watch = LeaseWatch(
            self.session,
            self.keys,
            self.worker_id,
            getattr(self.adapter, "cancel", _discard_when_done),
            self.options.lease_check_s,
        )
        finished = self._watch_for_the_end()
        self._say(  # once bound to the study: a refused vehicle stays a one-line error
            f"altraj worker {self.worker_id}: connected to "
            f"{', '.join(self.options.transport.connect) or 'the Zenoh network'}, "
            f"study {self.keys.study!r}, adapter {self.capabilities['adapter']}"
        )
        backoff = BACKOFF_MIN_S
        job: Job | None = None
        drain = _Drain(self.options.drain, self.keys.study)
        try:
            while not self.stop.is_set():
                if job is None:
                    reply = self._pull()
                    if isinstance(reply, Job):
                        job, backoff = reply, BACKOFF_MIN_S
                        drain.served_job()
                    elif drain.done(reply):
                        break
                    else:
                        pause = reply.retry_after_s if isinstance(reply, NoJob) else backoff
                        if reply is None:
                            backoff = min(2 * backoff, BACKOFF_MAX_S)
                        self.stop.wait(pause)
                        continue
                if not self._adapter_checked:
                    self._check_adapter()
                outcome = self._evaluate(job)
                if outcome is None:  # cancelled: nothing to send, ask for the next job
                    self.jobs_cancelled += 1
                    job = None
                    continue
                ack = self._send(job.job_id, outcome.payload)
                self.jobs_done += 1
                if log.isEnabledFor(logging.INFO):
                    log.info(
                        "job %s (attempt %d) %s in %.3g s, %s",
                        job.job_id,
                        job.attempt,
                        "failed" if outcome.failed else "done",
                        outcome.wall_s,
                        ack.status,
                    )
                job = ack.job
        finally:
            if finished is not None:
                undeclare(finished)
            self._watch.close()
            undeclare(token)
        if self.finished_reason:
            cancelled = f" ({self.jobs_cancelled} cancelled)" if self.jobs_cancelled else ""
            self._say(
                f"altraj worker {self.worker_id}: study {self.keys.study!r} finished "
                f"({self.finished_reason}) after {self.jobs_done} jobs here{cancelled}; exiting"
            )
        return 0

    def _say(self, line: str) -> None:
        if not self.options.quiet:
            print(line, file=sys.stderr, flush=True)

    def _watch_for_the_end(self) -> zenoh.Subscriber | None:
        """Subscribe to the study's finished key (not to its progress: three events a
        job): the end stops this worker after its current job (unless ``stay``, or the
        study was only stopped on request and may be resumed)."""
        if self.options.stay:
            return None

        def on_finished(sample: zenoh.Sample) -> None:
            try:
                finished = decode(Finished, sample.payload.to_bytes())
            except MessageError as exc:
                log.warning("unreadable finished message: %s", exc.reason)
                return
            if finished.reason != "stopped":
                self.finished_reason = finished.reason or "finished"
                self.stop.set()

        return self.session.declare_subscriber(self.keys.finished, on_finished)

    def _bind_vehicle(self) -> bool:
        """Give an adapter with a ``use_vehicle`` hook the study's vehicle, read from the
        study status (docs/protocol.md, "The study's vehicle"), before the first job;
        False if stopped while waiting for the study to be up."""
        use_vehicle = getattr(self.adapter, "use_vehicle", None)
        if use_vehicle is None:
            return True
        while not self.stop.is_set():
            status = self._status()
            if status is not None and "error" not in status.study_status:
                vehicle = status.study_status.get("vehicle")
                if isinstance(vehicle, dict):
                    use_vehicle(vehicle)
                else:
                    log.warning("the study publishes no vehicle: the adapter keeps its own")
                return True
            self.stop.wait(STATUS_RETRY_S)
        return False

    def _status(self) -> Status | None:
        """The study's status, or None if no orchestrator answered."""
        for reply in self.session.get(self.keys.status, timeout=PULL_TIMEOUT_S):
            if reply.ok is None:
                continue
            try:
                return decode(Status, reply.ok.payload.to_bytes())
            except MessageError as exc:
                log.error("unreadable status: %s", exc.reason)
        return None

    def _check_adapter(self) -> None:
        """Before the first job: raise :class:`AdapterMismatch` if the study declares
        another adapter (name, version or config hash) than this worker's. A study
        that declares none accepts any; without an answer the check waits for the next
        job."""
        status = self._status()
        if status is None:
            return
        declared = status.study_status.get("adapter")
        if isinstance(declared, str) and declared and declared != self.adapter_id:
            raise AdapterMismatch(
                f"study {self.keys.study!r} declares adapter {declared!r}; this worker "
                f"runs {self.adapter_id!r} (start it with the study's --adapter and "
                "--adapter-config)"
            )
        self._adapter_checked = True

    def _pull(self) -> Job | NoJob | None:
        """One pull; None when no orchestrator answered (not up, or timed out)."""
        request = JobRequest(worker_id=self.worker_id, capabilities=self.capabilities)
        replies = self.session.get(self.keys.jobs, payload=request.encode(), timeout=PULL_TIMEOUT_S)
        for reply in replies:
            answer = reply.ok  # each read of the attribute builds a new object
            if answer is None:
                log.debug("pull error: %s", _text(reply.err.payload.to_bytes()))
                continue
            try:
                return decode_job_reply(answer.payload.to_bytes())
            except MessageError as exc:
                log.error("unreadable job reply: %s", exc.reason)
        return None

    def _evaluate(self, job: Job) -> _Outcome | None:
        """Run the adapter on ``job``; the result asks for the next job unless stopping.
        None if the job was cancelled meanwhile (its outcome, whatever it is, is dropped)."""
        assert self._watch is not None
        start = time.perf_counter()
        y, failure, diagnostics = None, None, {}
        try:
            with self._watch.watching(job) as watched:
                if watched.cancelled:  # its lease was revoked before it started
                    raise JobCancelled(job.job_id)
                out = self.adapter.evaluate(np.array(job.z), job_id=job.job_id, attempt=job.attempt)
            values, diagnostics = split_output(out)
            y = tuple(values.tolist())
        except JobCancelled:
            pass
        except AdapterFailure as exc:
            failure = _failure(exc.failure_class, exc.message, exc.log_tail)
        except Exception as exc:  # the code's own error: this point cannot be computed
            failure = _failure(
                FailureClass.PERMANENT, f"{type(exc).__name__}: {exc}", traceback.format_exc()
            )
        wall_s = time.perf_counter() - start
        if watched.cancelled:
            log.warning("job %s discarded after %.3g s: %s", job.job_id, wall_s, watched.reason)
            return None
        if failure is not None:
            log.warning(
                "job %s failed (%s) after %.3g s: %s",
                job.job_id,
                failure.failure_class,
                wall_s,
                failure.message,
            )
        else:
            log.info("job %s attempt %d done in %.3g s", job.job_id, job.attempt, wall_s)
        payload = result_json(
            job,
            self.worker_id,
            y=y,
            failure=failure,
            wall_s=wall_s,
            want_job=not self.stop.is_set(),
            capabilities=self._capabilities_json,
            diagnostics=diagnostics,
        )
        return _Outcome(payload, failure is not None, wall_s)

    def _send(self, job_id: str, payload: bytes) -> Ack:
        """Send the result of job ``job_id`` until an ack arrives (retrying with backoff,
        forever)."""
        backoff = BACKOFF_MIN_S
        while True:
            for reply in self.session.get(
                self.keys.results, payload=payload, timeout=RESULT_TIMEOUT_S
            ):
                answer = reply.ok  # each read of the attribute builds a new object
                if answer is None:
                    log.warning(
                        "result %s not acknowledged: %s",
                        job_id,
                        _text(reply.err.payload.to_bytes()),
                    )
                    continue
                try:
                    ack = decode(Ack, answer.payload.to_bytes())
                except MessageError as exc:
                    log.error("unreadable ack: %s", exc.reason)
                    continue
                if ack.status != "accepted":
                    log.warning("result %s %s: %s", job_id, ack.status, ack.reason)
                return ack
            time.sleep(backoff)
            backoff = min(2 * backoff, BACKOFF_MAX_S)


class _Outcome(NamedTuple):
    """A job's result as it goes out: the bytes of its :class:`Result`, and what the
    job's log line says of it (a tuple: one is built per job)."""

    payload: bytes
    failed: bool
    wall_s: float


def _discard_when_done(job_id: str) -> None:
    """The cancel "hook" of an in-process adapter: a Python call cannot be interrupted
    safely (a thread cannot be killed), so it runs to its end and is then discarded."""
    log.info("job %s: the in-process adapter cannot be interrupted; its result is dropped", job_id)


class _Drain:
    """When a ``--drain`` worker is done: once an orchestrator answered "no job" (not
    paused), or, after one served it, once none answers (it is gone). Before any
    orchestrator answers it waits: the study may not be served yet."""

    def __init__(self, enabled: bool, study: str) -> None:
        self.enabled = enabled
        self.study = study
        self.served = False
        self.announced = False

    def done(self, reply: Job | NoJob | None) -> bool:
        if not self.enabled:
            return False
        if isinstance(reply, NoJob):
            self.served = True
            if not reply.paused:
                log.info("no job given: drained")
            return not reply.paused
        if self.served:
            log.info("no orchestrator answers any more: drained")
            return True
        if not self.announced:
            print(
                f"altraj worker: waiting for study {self.study} to be served",
                file=sys.stderr,
                flush=True,
            )
            self.announced = True
        return False

    def served_job(self) -> None:
        self.served = True


def _failure(cls: FailureClass, message: str, log_tail: str) -> Failure:
    return Failure(
        failure_class=cls,
        message=message[:MAX_MESSAGE_CHARS],
        log_tail=log_tail[-MAX_LOG_TAIL_CHARS:],
    )


def _text(data: bytes) -> str:
    return data.decode("utf-8", "replace")[:200]


def run_worker(options: WorkerOptions) -> int:
    """Run one worker process to completion: adapter, session, token, loop; returns its status."""
    signals = _StopSignals()
    signals.install()
    adapter = build_adapter(
        options.spec,
        cores=options.cores_per_job,
        job_timeout_s=options.job_timeout_s,
        worker_id=options.worker_id or default_worker_id(),
    )
    try:
        session = open_until(
            options.transport, signals.stop, options.connect_timeout_s, "the Zenoh router"
        )
        if session is None:
            log.info("stopped before the router answered: no job was taken")
            return 0
        try:
            return Worker(session, options, adapter, signals.stop).run()
        except Abandon as exc:
            log.warning("%s again: abandoning the current job", exc)
            return 143
        finally:
            signals.closing = True
            session.close()
    finally:
        adapter.close()
        signals.restore()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``altraj worker``."""
    parser.add_argument("--study", required=True, help="study name (key prefix altraj/<study>/)")
    add_adapter_arguments(parser)
    parser.add_argument("--cost", type=float, metavar="SECONDS", help="adapter cost_s option")
    parser.add_argument(
        "--cores-per-job",
        type=int,
        default=1,
        metavar="N",
        help="cores one job uses ($cores in command templates; docs/adapters.md)",
    )
    parser.add_argument(
        "--job-timeout",
        type=float,
        metavar="SECONDS",
        help="wall-clock limit of one job for in-process adapters (python, plugins, the "
        "built-in model): they then run in a child process killed at the limit",
    )
    parser.add_argument(
        "--lease-check",
        type=float,
        default=LEASE_CHECK_S,
        metavar="SECONDS",
        help="while a job runs, ask this often whether its lease was revoked (default "
        f"{LEASE_CHECK_S:g}; a revocation is also pushed at once)",
    )
    parser.add_argument("--processes", type=int, default=1, metavar="N", help="worker processes")
    parser.add_argument("--drain", action="store_true", help="exit once no job is given")
    parser.add_argument(
        "--stay",
        action="store_true",
        help="keep serving after the study finishes (default: exit when it does)",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="no line on stderr on connect and on exit"
    )
    parser.add_argument("--id", dest="worker_id", default="", help="worker id (default host-pid)")
    parser.add_argument("-v", "--verbose", action="store_true", help="one log line per job")
    add_transport_arguments(parser)


def options_from_args(args: argparse.Namespace) -> WorkerOptions:
    """Validate the command line into :class:`WorkerOptions` (one-line UserError if bad)."""
    if args.processes < 1:
        raise UserError(f"--processes must be at least 1, got {args.processes}")
    if args.cost is not None and not (args.cost >= 0 and np.isfinite(args.cost)):
        raise UserError(f"--cost must be a finite number of seconds >= 0, got {args.cost}")
    check_job_limits(args.cores_per_job, args.job_timeout)
    if not (args.lease_check > 0 and np.isfinite(args.lease_check)):
        raise UserError(
            f"--lease-check must be a finite number of seconds > 0, got {args.lease_check}"
        )
    spec = spec_from_args(args, **({} if args.cost is None else {"cost_s": args.cost}))
    return WorkerOptions(
        study=args.study,
        transport=transport_from_args(args, mode="client", lease_ms=WORKER_LEASE_MS),
        adapter=spec.name,
        adapter_options=spec.options,
        worker_id=args.worker_id,
        drain=args.drain,
        connect_timeout_s=connect_timeout_from_args(args, CONNECT_TIMEOUT_S),
        adapter_base_dir=str(spec.base_dir),
        cores_per_job=args.cores_per_job,
        job_timeout_s=args.job_timeout,
        lease_check_s=args.lease_check,
        stay=args.stay,
        quiet=args.quiet,
    )


def run(args: argparse.Namespace) -> int:
    """``altraj worker``: one worker, or a pool of ``--processes`` workers."""
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    options = options_from_args(args)
    if args.processes == 1:
        return run_worker(options)
    from altraj.worker.pool import run_pool

    return run_pool(options, args.processes)


def main(argv: list[str] | None = None) -> int:
    """``python -m altraj.worker.service``: the same as ``altraj worker``."""
    parser = argparse.ArgumentParser(prog="altraj worker", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except UserError as exc:
        parser.exit(2, f"altraj worker: error: {exc}\n")


if __name__ == "__main__":
    raise SystemExit(main())
