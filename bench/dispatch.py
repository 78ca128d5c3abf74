"""``altraj bench dispatch``: per-job overhead of the Zenoh job protocol.

Part 1, no-op jobs (an adapter answering a constant y at once) with ``--workers``
worker processes, three ways in the same run:

* ``full``: the altraj protocol (:class:`~altraj.orchestrator.dispatcher.Dispatcher` in an
  embedded router, ``altraj worker --adapter altraj.bench.dispatch:make`` processes):
  validated messages, leases, acks after ``record``, progress events;
* ``raw``: a raw Zenoh get-queue (:mod:`altraj.bench.zenoh_raw`), the floor;
* ``pool``: ``concurrent.futures.ProcessPoolExecutor`` with the same function.

The three run in one child process, in ``--repeats`` interleaved rounds (one
batch of each per round), so they share the machine's load; the ratio
full / raw is the median of the per-round ratios. The CPU time (user + system) that
the orchestrator side (every thread of the measuring process) and the workers of
each kind spend during the timed batches is reported per job too (Linux ``/proc``).
The clock of a batch runs from the first submission (raw: the first job's encoding)
to the last result recorded, and the waiting thread
is woken once per batch for all three (a consumer blocked in
``Dispatcher.take_results`` would be woken once per result and pay a GIL
hand-off each time).

Part 2, ``--sleep-workers 16,32``: the full protocol with that many workers on
``--sleep-ms`` sleep jobs (``--sleep-jobs`` per worker); efficiency = ideal wall
time (jobs x sleep / workers) / measured wall time. Worker sessions run
``--threads`` to a process (one Zenoh session and one liveliness token each).

Every Zenoh measurement runs in a child process (``python -m altraj.bench.dispatch
--phase ...``) that starts its workers before it opens its session (never fork
after ``zenoh.open``); all traffic stays on 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, wait
from contextlib import contextmanager
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from altraj.bench.timing import machine
from altraj.bench.zenoh_raw import NOOP_Y, noop
from altraj.common.errors import UserError
from altraj.common.processes import proc_stat, python_command, spawn, stop_processes

STUDY = "bench-dispatch"
ADAPTER = "altraj.bench.dispatch:make"
WARMUP_PER_WORKER = 5
START_TIMEOUT_S = 120.0
BATCH_TIMEOUT_S = 300.0


# -- the adapter the workers load -----------------------------------------------------


class NoopAdapter:
    """Returns :data:`altraj.bench.zenoh_raw.NOOP_Y`, after sleeping ``cost_s`` if it is > 0."""

    name = "bench-noop"

    def __init__(self, cost_s: float = 0.0) -> None:
        self.cost_s = cost_s

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        """The constant output (the point and the ids are ignored)."""
        if self.cost_s > 0:
            time.sleep(self.cost_s)
        return np.array(noop(z))

    def close(self) -> None:
        """Nothing to release."""


def make(options: dict[str, Any]) -> NoopAdapter:
    """Worker factory (``--adapter altraj.bench.dispatch:make [--cost S]``)."""
    return NoopAdapter(float(options.get("cost_s", 0.0)))


# -- arguments ------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``altraj bench dispatch``."""
    parser.add_argument("--jobs", type=int, default=2000, help="no-op jobs per measurement")
    parser.add_argument("--workers", type=int, default=2, help="workers of the no-op part")
    parser.add_argument(
        "--sleep-workers",
        default="16,32",
        metavar="N,N",
        help="worker counts of the sleep part ('' skips it; default 16,32)",
    )
    parser.add_argument("--sleep-ms", type=float, default=50.0, help="sleep job length [ms]")
    parser.add_argument("--sleep-jobs", type=int, default=20, help="sleep jobs per worker")
    parser.add_argument("--threads", type=int, default=8, help="worker sessions per process")
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed batches per measurement (median reported)"
    )
    parser.add_argument(
        "--journal",
        action="store_true",
        help="the full protocol journals its results and leases (fsync'd, a temporary "
        "file), as the service's store does",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _add_phase_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--phase", choices=("noop", "full", "host"), required=True)
    parser.add_argument("--cost", type=float, default=0.0, help="sleep per job [s]")
    parser.add_argument("--connect", help="host phase: router endpoint")
    parser.add_argument("--prefix", default="w", help="host phase: worker id prefix")
    parser.add_argument("--max-s", type=float, default=900.0, help="host phase: lifetime cap")


def _worker_counts(text: str) -> list[int]:
    counts = [int(part) for part in text.split(",") if part.strip()]
    if any(n < 1 for n in counts):
        raise ValueError(f"--sleep-workers must list positive counts, got {text!r}")
    return counts


# -- the parent: run every measurement, print the table ------------------------------


def run(args: argparse.Namespace) -> int:
    """Run part 1 (full / raw / pool) and part 2 (sleep efficiency); print the table."""
    counts = (args.jobs, args.workers, args.sleep_jobs, args.threads, args.repeats)
    if min(counts) < 1:
        raise UserError("--jobs, --workers, --sleep-jobs, --threads and --repeats must be >= 1")
    out: dict[str, Any] = {"machine": machine(), "jobs": args.jobs, "workers": args.workers}
    noop_rows = _child_phase(
        "noop", args.workers, args.jobs, repeats=args.repeats, journal=args.journal
    )
    out["full_over_raw"] = noop_rows.pop("full_over_raw")
    for name, row in noop_rows.items():
        _say(f"{name:5s} {row['us_per_job']:8.1f} µs/job  {row['jobs_per_s']:8.0f} jobs/s")
        if "cpu_us_per_job" in row:
            cpu = row["cpu_us_per_job"]
            _say(
                f"{name:5s} CPU µs/job: orchestrator {cpu['orchestrator']:.0f}, "
                f"workers {cpu['workers']:.0f}"
            )
    _say(f"full / raw (median of the paired rounds) = {out['full_over_raw']:.2f}x")
    out["noop"] = noop_rows
    out["sleep"] = [
        _sleep_row(n, args.sleep_jobs * n, args.sleep_ms / 1000.0, args.threads, args.repeats)
        for n in _worker_counts(args.sleep_workers)
    ]
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        _print_table(out)
    return 0


def _say(line: str) -> None:
    print(f"bench dispatch: {line}", file=sys.stderr, flush=True)


def _rate(jobs: int, walls: list[float], **extra: Any) -> dict[str, Any]:
    """The row of one measurement: the median of the timed batches, and the best one."""
    wall = statistics.median(walls)
    return {
        "jobs": jobs,
        "wall_s": wall,
        "us_per_job": wall / jobs * 1e6,
        "best_us_per_job": min(walls) / jobs * 1e6,
        "jobs_per_s": jobs / wall,
        "walls_s": walls,
        **extra,
    }


def _child_phase(
    phase: str,
    workers: int,
    jobs: int,
    *,
    cost: float = 0.0,
    threads: int = 1,
    repeats: int = 1,
    journal: bool = False,
) -> dict[str, Any]:
    """Run one Zenoh measurement in a child process; returns its JSON row."""
    cmd = python_command(
        "-m",
        "altraj.bench.dispatch",
        "--phase",
        phase,
        "--workers",
        str(workers),
        "--jobs",
        str(jobs),
        "--cost",
        repr(cost),
        "--threads",
        str(threads),
        "--repeats",
        str(repeats),
        *(["--journal"] if journal else []),
    )
    done = subprocess.run(cmd, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"bench dispatch --phase {phase} failed (exit {done.returncode})")
    return json.loads(done.stdout.decode().strip().splitlines()[-1])


def _sleep_row(
    workers: int, jobs: int, sleep_s: float, threads: int, repeats: int
) -> dict[str, Any]:
    """The full protocol on sleep jobs: efficiency = ideal / measured wall time."""
    row = _child_phase("full", workers, jobs, cost=sleep_s, threads=threads, repeats=repeats)
    ideal = jobs * sleep_s / workers
    row.update(sleep_s=sleep_s, ideal_s=ideal, efficiency=ideal / row["wall_s"])
    _say(
        f"sleep {workers:3d} workers: {row['wall_s']:.3f} s for {jobs} jobs of "
        f"{sleep_s * 1e3:g} ms (ideal {ideal:.3f} s): efficiency {row['efficiency']:.3f}"
    )
    return row


def _print_table(out: dict[str, Any]) -> None:
    m = out["machine"]
    print(f"altraj bench dispatch  {m['date']}  {m['cpus']} CPUs  Python {m['python']}")
    print(f"no-op jobs: {out['jobs']}, workers: {out['workers']}")
    print(f"{'':6s} {'µs/job':>9s} {'jobs/s':>9s}")
    for name, row in out["noop"].items():
        print(f"{name:6s} {row['us_per_job']:9.1f} {row['jobs_per_s']:9.0f}")
    print(f"full / raw = {out['full_over_raw']:.2f}x")
    for name in ("raw", "full"):
        cpu = out["noop"][name]["cpu_us_per_job"]
        print(
            f"{name} CPU µs/job: orchestrator {cpu['orchestrator']:.0f}, "
            f"workers {cpu['workers']:.0f}"
        )
    if out["sleep"]:
        print(f"{'workers':>7s} {'jobs':>6s} {'sleep ms':>8s} {'ideal s':>8s} {'wall s':>8s} eff")
    for row in out["sleep"]:
        print(
            f"{row['workers']:7d} {row['jobs']:6d} {row['sleep_s'] * 1e3:8.1f} "
            f"{row['ideal_s']:8.3f} {row['wall_s']:8.3f} {row['efficiency']:.3f}"
        )


# -- the children ---------------------------------------------------------------------


@contextmanager
def _router(commands: Callable[[str], list[list[str]]]) -> Iterator[Any]:
    """Start the processes ``commands(endpoint)``, then open an embedded router on
    ``endpoint`` (a free 127.0.0.1 port); on exit stop the processes, close the session."""
    from altraj.common.session import open_session, router_transport
    from altraj.orchestrator.commands.run import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = spawn(commands(endpoint))  # before the session: never fork after zenoh.open
    session = None
    try:
        session = open_session(router_transport((endpoint,)))
        yield session, procs
    finally:
        stop_processes(procs, grace_s=10.0)
        if session is not None:
            session.close()


@contextmanager
def _serving(session: Any, workers: int, journal: bool) -> Iterator[tuple[Any, _Recorder]]:
    """A dispatcher of the bench study on ``session``, once ``workers`` workers are live
    and warmed up; it yields (dispatcher, recorder). ``journal``: results and leases
    go to an fsync'd journal in a temporary directory."""
    from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
    from altraj.orchestrator.journal import Journal

    config = DispatcherConfig(lease_s=60.0)
    with tempfile.TemporaryDirectory(prefix="altraj-bench-") as tmp:
        recorder = _Recorder(Journal(Path(tmp) / "journal") if journal else None)
        on_lease = recorder.leased if journal else None
        with Dispatcher(
            session, STUDY, record=recorder.record, config=config, on_lease=on_lease
        ) as dispatcher:
            _wait_until(lambda: len(dispatcher.snapshot().workers) >= workers, "workers")
            _full_batch(dispatcher, recorder, "warm", workers * WARMUP_PER_WORKER)
            yield dispatcher, recorder
        recorder.close()
    if any(r.y is None or tuple(r.y) != NOOP_Y for r in recorder.results):
        raise RuntimeError("a no-op job came back wrong")


def _full_row(jobs: int, walls: list[float], dispatcher: Any, recorder: _Recorder) -> dict:
    status = dispatcher.snapshot()
    return _rate(
        jobs,
        walls,
        workers=len(status.workers),
        recorded=len(recorder.results),
        requeued=status.requeued,
        rejected=status.rejected,
        fsyncs_per_job=recorder.appends / max(1, len(recorder.results)),
    )


def _phase_full(
    workers: int, jobs: int, cost: float, threads: int, repeats: int, journal: bool
) -> dict[str, Any]:
    """The altraj dispatcher in an embedded router with ``workers`` workers."""
    commands = partial(_full_worker_commands, workers, cost=cost, threads=threads)
    with _router(commands) as (session, _), _serving(session, workers, journal) as serving:
        dispatcher, recorder = serving
        walls = [_full_batch(dispatcher, recorder, f"job{r}", jobs) for r in range(repeats)]
        return _full_row(jobs, walls, dispatcher, recorder)


def _phase_noop(workers: int, jobs: int, repeats: int, journal: bool) -> dict[str, Any]:
    """Pool, raw queue and full protocol on no-op jobs, in interleaved rounds (each
    round times one batch of each), so that all three see the same machine load."""
    from altraj.bench.zenoh_raw import RawQueue

    key = "altraj-bench/raw/jobs"

    def commands(endpoint: str) -> list[list[str]]:
        raw = python_command("-m", "altraj.bench.zenoh_raw", "--connect", endpoint, "--key", key)
        return [raw] * workers + _full_worker_commands(workers, endpoint, cost=0.0, threads=1)

    points = [(float(i), 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(jobs)]
    walls: dict[str, list[float]] = {"pool": [], "raw": [], "full": []}
    cpu = {"raw": _CpuMeter(), "full": _CpuMeter()}
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        _pool_batch(pool, points[: workers * WARMUP_PER_WORKER])  # children up before zenoh
        with _router(commands) as (session, procs):
            raw = RawQueue(session, key)
            pids = {
                "raw": [p.pid for p in procs[:workers]],
                "full": [p.pid for p in procs[workers:]],
            }
            with _serving(session, workers, journal) as (dispatcher, recorder):
                raw.run_batch(workers * WARMUP_PER_WORKER, timeout_s=START_TIMEOUT_S)
                for r in range(repeats):
                    walls["pool"].append(_pool_batch(pool, points))
                    with cpu["raw"].measure(pids["raw"]):
                        walls["raw"].append(raw.run_batch(jobs, timeout_s=BATCH_TIMEOUT_S))
                    with cpu["full"].measure(pids["full"]):
                        walls["full"].append(_full_batch(dispatcher, recorder, f"job{r}", jobs))
                full = _full_row(jobs, walls["full"], dispatcher, recorder)
            raw.close()
    ratios = [f / r for f, r in zip(walls["full"], walls["raw"], strict=True)]
    full["cpu_us_per_job"] = cpu["full"].per_job(jobs * repeats)
    return {
        "pool": _rate(jobs, walls["pool"], workers=workers),
        "raw": _rate(
            jobs, walls["raw"], workers=workers, cpu_us_per_job=cpu["raw"].per_job(jobs * repeats)
        ),
        "full": full,
        "full_over_raw": statistics.median(ratios),
    }


class _CpuMeter:
    """CPU time (user + system) spent during the timed batches of one kind: by this
    process (the orchestrator side: every thread, Zenoh's included) and by that kind's
    worker processes (Linux ``/proc``, 1/CLK_TCK resolution; NaN where it is missing)."""

    def __init__(self) -> None:
        self.orchestrator_s = 0.0
        self.workers_s = 0.0

    @contextmanager
    def measure(self, pids: list[int]) -> Iterator[None]:
        own, theirs = time.process_time(), _processes_cpu_s(pids)
        yield
        self.orchestrator_s += time.process_time() - own
        self.workers_s += _processes_cpu_s(pids) - theirs

    def per_job(self, jobs: int) -> dict[str, float]:
        """µs of CPU per job: the orchestrator side, and all workers together."""
        return {
            "orchestrator": self.orchestrator_s / jobs * 1e6,
            "workers": self.workers_s / jobs * 1e6,
        }


def _processes_cpu_s(pids: list[int]) -> float:
    """User + system CPU seconds of ``pids`` so far (NaN without ``/proc``)."""
    total = 0.0
    for pid in pids:
        try:
            fields = proc_stat(pid)
        except OSError:
            return math.nan
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def _pool_batch(pool: ProcessPoolExecutor, points: list[tuple[float, ...]]) -> float:
    """One future per point on the process pool; returns the wall time [s]."""
    start = time.perf_counter()
    done, _ = wait([pool.submit(noop, p) for p in points])
    wall = time.perf_counter() - start
    if any(f.result() != NOOP_Y for f in done):
        raise RuntimeError("process pool returned a wrong value")
    return wall


def _full_worker_commands(
    workers: int, endpoint: str, *, cost: float, threads: int
) -> list[list[str]]:
    """``altraj worker`` processes (threads == 1) or host processes of ``threads`` workers."""
    if threads == 1:
        base = ["-m", "altraj.worker.service", "--study", STUDY, "--connect", endpoint]
        base += ["--adapter", ADAPTER, "--cost", repr(cost)]
        return [python_command(*base, "--id", f"w{i}") for i in range(workers)]
    hosts = math.ceil(workers / threads)
    return [
        python_command(
            "-m",
            "altraj.bench.dispatch",
            "--phase",
            "host",
            "--connect",
            endpoint,
            "--workers",
            str(min(threads, workers - h * threads)),
            "--cost",
            repr(cost),
            "--prefix",
            f"h{h}",
        )
        for h in range(hosts)
    ]


class _Recorder:
    """The dispatcher's ``record``: keeps the results (journaled first when it has a
    journal: one append, one fsync, a call) and wakes the waiter once a batch is
    complete (like the raw queue, not once per result)."""

    def __init__(self, journal: Any = None) -> None:
        self.journal = journal
        self.appends = 0  # journal appends (fsyncs) of results and leases
        self.results: list[Any] = []
        self._lock = threading.Lock()
        self._target = 0
        self._reached = threading.Event()

    def record(self, results: Any) -> None:
        if self.journal is not None:
            self.journal.append(*({"event": "finished", "job_id": r.job_id} for r in results))
        with self._lock:
            self.appends += self.journal is not None
            self.results.extend(results)
            if len(self.results) >= self._target:
                self._reached.set()

    def expect(self, more: int) -> None:
        """The next :meth:`wait` returns once ``more`` further results are recorded."""
        with self._lock:
            self._target = len(self.results) + more
            self._reached.clear()

    def leased(self, leases: Any) -> None:
        """The dispatcher's ``on_lease``: one journal append for the leases given together."""
        self.journal.append(
            *({"event": "leased", "job_id": j, "lease_id": t, "worker_id": w} for j, t, w in leases)
        )
        with self._lock:
            self.appends += 1

    def close(self) -> None:
        if self.journal is not None:
            self.journal.close()

    def wait(self, timeout_s: float) -> None:
        if not self._reached.wait(timeout_s):
            raise RuntimeError(f"jobs not back within {timeout_s:g} s")


def _full_batch(dispatcher: Any, recorder: _Recorder, prefix: str, jobs: int) -> float:
    """Submit ``jobs`` jobs and wait until all are recorded; returns the wall time [s]."""
    recorder.expect(jobs)
    start = time.perf_counter()
    for i in range(jobs):
        dispatcher.submit(f"{prefix}-{i}", (float(i), 0.0, 0.0, 0.0, 0.0, 0.0))
    recorder.wait(BATCH_TIMEOUT_S)
    wall = time.perf_counter() - start
    returned = 0  # every recorded result is also returned (just after its record call)
    deadline = time.monotonic() + START_TIMEOUT_S
    while returned < jobs and time.monotonic() < deadline:
        returned += len(dispatcher.take_results(timeout=1.0))
    if returned != jobs or dispatcher.take_results():
        raise RuntimeError("the dispatcher returned a different number of results")
    return wall


def _wait_until(predicate: Any, what: str, timeout_s: float = START_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _phase_host(endpoint: str, count: int, cost: float, prefix: str, max_s: float) -> int:
    """``count`` altraj workers as threads of this process, one session each, until SIGTERM."""
    from altraj.common.session import client_transport, open_session
    from altraj.worker.service import WORKER_LEASE_MS, Worker, WorkerOptions

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    transport = client_transport((endpoint,), lease_ms=WORKER_LEASE_MS)
    sessions = [open_session(transport) for _ in range(count)]
    try:
        threads = []
        for i, session in enumerate(sessions):
            options = WorkerOptions(STUDY, transport, ADAPTER, worker_id=f"{prefix}-{i}")
            worker = Worker(session, options, make({"cost_s": cost}), stop)
            threads.append(threading.Thread(target=worker.run, daemon=True))
        for thread in threads:
            thread.start()
        deadline = time.monotonic() + max_s
        while any(t.is_alive() for t in threads) and not stop.wait(0.2):
            if time.monotonic() > deadline:
                stop.set()
        for thread in threads:
            thread.join(timeout=5.0)
    finally:
        for session in sessions:
            session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m altraj.bench.dispatch --phase full|raw|host ...``: one JSON line."""
    parser = argparse.ArgumentParser(prog="altraj.bench.dispatch")
    add_arguments(parser)
    _add_phase_arguments(parser)
    args = parser.parse_args(argv)
    if args.phase == "host":
        return _phase_host(args.connect, args.workers, args.cost, args.prefix, args.max_s)
    if args.phase == "noop":
        row = _phase_noop(args.workers, args.jobs, args.repeats, args.journal)
    else:
        row = _phase_full(
            args.workers, args.jobs, args.cost, args.threads, args.repeats, args.journal
        )
    sys.stdout.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
