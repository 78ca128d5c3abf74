"""``altraj bench faults``: a soak of repeated SIGKILLs of workers and of the orchestrator.

A real ``altraj orchestrator`` (embedded router on a free loopback port) serves a
study to ``--workers`` real ``altraj worker`` processes. A loop SIGKILLs, at random
intervals, either a random worker (one in the middle of a job when there is one;
restarted at once with the same id) or the orchestrator (restarted with
``--resume`` on the same store and port; the workers stay up and reconnect by
themselves) until ``--kills`` kills were injected. When a
study completes before that, another one starts (a new *round*). Then the last
study is left to complete and every store is audited (:func:`audit`): jobs lost,
duplicate rows, evaluations recomputed after they were durable.

The workers run :class:`AuditedAdapter` (``--adapter altraj.bench.faults:make_adapter``):
the representative model plus an evaluation log, one JSON line when an evaluation
starts (with whether its job was already durable in the study's journal at that
moment) and one when it ends (with its y). The fault tests (``tests/faults``)
use the same adapter, command lines and audit.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from altraj.common.processes import python_command, stop_processes
from altraj.orchestrator.journal import read_journal

if TYPE_CHECKING:  # the heavy imports wait until they are needed (`altraj --help` stays fast)
    import numpy as np
    from numpy.typing import NDArray

    from altraj.worker.adapters.representative import RepresentativeAdapter

RACE_S = 0.5  # a job leased just before a pre-restart result finished it starts within this
ORCHESTRATOR_START_S = 60.0  # how long a (re)started orchestrator gets to create its store
STUDY_FINISH_S = 900.0  # how long the last study of a soak gets to complete after the kills


# -- the study and the processes ---------------------------------------------------------


def write_study_config(
    path: Path,
    *,
    budget: int = 36,
    t_final_s: float = 40.0,
    rule: str = "budget",
    initial_points: int = 12,
    mode: str = "sync",
) -> Path:
    """A short study's TOML: ``budget`` exact calls, a ``t_final_s`` trajectory [s]."""
    path.write_text(
        f'[stop]\nbudget = {budget}\nrule = "{rule}"\n'
        f"[integrator]\nt_final_s = {t_final_s}\n"
        f'[infill]\ninitial_points = {initial_points}\nmode = "{mode}"\n',
        encoding="utf-8",
    )
    return path


def journal_of(store: Path) -> Path:
    """The journal next to a study store (``altraj.orchestrator.store.journal_path``)."""
    from altraj.orchestrator.store import journal_path

    return journal_path(store)


def write_adapter_config(path: Path, *, evaluations_log: Path, store: Path) -> Path:
    """The ``--adapter-config`` TOML of :func:`make_adapter` for the study in ``store``."""
    path.write_text(
        "[adapter]\n"
        f"log = {json.dumps(str(evaluations_log))}\n"
        f"journal = {json.dumps(str(journal_of(store)))}\n",
        encoding="utf-8",
    )
    return path


def orchestrator_command(
    study: str,
    out: Path,
    listen: str,
    *,
    config: Path | None = None,
    resume: bool = False,
    lease_s: float | None = None,
    connect: Sequence[str] = (),
) -> list[str]:
    """``altraj orchestrator`` serving ``study`` from ``out`` on ``listen`` (JSON summary)."""
    cmd = python_command("-m", "altraj.orchestrator.cli", "orchestrator", "--study", study)
    cmd += ["--out", str(out), "--listen", listen, "--json"]
    if config is not None and not resume:
        cmd += ["--config", str(config)]
    if resume:
        cmd.append("--resume")
    if lease_s is not None:
        cmd += ["--lease", repr(lease_s)]
    for endpoint in connect:
        cmd += ["--connect", endpoint]
    return cmd


def worker_command(
    study: str, connect: str, worker_id: str, adapter_config: Path, cost_s: float
) -> list[str]:
    """``altraj worker`` running :class:`AuditedAdapter` at ``cost_s`` seconds per call."""
    cmd = python_command("-m", "altraj.orchestrator.cli", "worker", "--study", study)
    cmd += ["--connect", connect, "--id", worker_id, "--cost", repr(cost_s)]
    return [
        *cmd,
        "--adapter",
        "altraj.bench.faults:make_adapter",
        "--adapter-config",
        str(adapter_config),
    ]


# -- the audited adapter (runs in the workers) -------------------------------------------


class AuditedAdapter:
    """The representative model, logging every evaluation to a JSON-lines file.

    ``start`` lines carry ``job_id``, ``attempt``, ``z``, ``pid``, ``time`` and
    ``already_finished``: whether the job was durably finished in ``journal``
    when the evaluation started (a recomputation, which must never happen);
    ``end`` lines add ``y`` (or ``error``). One ``os.write`` per line on an
    ``O_APPEND`` file, so lines of concurrent workers do not interleave.
    """

    name = "fault-audit"

    def __init__(self, log: Path, journal: Path, cost_s: float = 0.0) -> None:
        from altraj.worker.adapters.representative import RepresentativeAdapter

        self.inner: RepresentativeAdapter = RepresentativeAdapter(cost_s=cost_s)
        self.journal = journal
        self._fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def _log(self, **event: Any) -> None:
        line = json.dumps({**event, "pid": os.getpid(), "time": time.time()}) + "\n"
        os.write(self._fd, line.encode())

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        """z (6,) -> y (4,) of the representative model, logged before and after."""
        finished = {e["job_id"] for e in read_journal(self.journal) if e.get("event") == "finished"}
        common = {"job_id": job_id, "attempt": attempt, "z": [float(v) for v in z]}
        self._log(event="start", already_finished=job_id in finished, **common)
        try:
            y = self.inner.evaluate(z, job_id=job_id, attempt=attempt)
        except Exception as exc:
            self._log(event="end", y=None, error=str(exc)[:200], **common)
            raise
        self._log(event="end", y=[float(v) for v in y], **common)
        return y

    def close(self) -> None:
        """Close the log."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def make_adapter(options: dict[str, Any]) -> AuditedAdapter:
    """Factory for ``--adapter altraj.bench.faults:make_adapter``: options ``log`` (evaluation
    log), ``journal`` (the study's journal) and ``cost_s`` (from ``--cost``)."""
    return AuditedAdapter(
        Path(options["log"]), Path(options["journal"]), float(options.get("cost_s", 0.0))
    )


# -- the audit ---------------------------------------------------------------------------


class JournalWatcher:
    """Notes when each job id first appears ``finished`` in a journal (a polling thread).

    The journal has no timestamps; these times let :func:`audit` tell a job handed out
    *before* it became durable (a worker idle at an orchestrator restart leased a
    resumed job a few ms before the pre-restart result for it arrived: at-least-once
    execution) from one handed out *after* (a recomputation).
    """

    def __init__(self, journal: Path, period_s: float = 0.02) -> None:
        self.journal = journal
        self.period_s = period_s
        self.times: dict[str, float] = {}
        self._offset = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="journal-watcher", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.poll()

    def poll(self) -> dict[str, float]:
        """Read the complete lines appended since the last poll; a copy of the times."""
        with self._lock:
            self._read()
            return dict(self.times)

    def _read(self) -> None:
        try:
            with open(self.journal, "rb") as fh:
                fh.seek(self._offset)
                data = fh.read()
        except FileNotFoundError:
            return
        now, end = time.time(), data.rfind(b"\n") + 1
        self._offset += end
        for line in data[:end].splitlines():
            try:
                event = json.loads(line)
            except ValueError:
                continue
            if isinstance(event, dict) and event.get("event") == "finished":
                self.times.setdefault(str(event["job_id"]), now)

    def stop(self) -> None:
        """Stop polling (after a last poll)."""
        self._stop.set()
        self._thread.join()
        self.poll()


@dataclass
class Audit:
    """What a study's store, journal and evaluation log say about its faults.

    ``failed_rows`` counts the DoE rows of failed jobs (e.g. a job whose worker was
    killed ``max_attempts`` times in a row: given up, by design). Job-id lists name the
    offenders of each invariant (empty when it holds):
    ``duplicate_rows`` (a job id twice in the DoE, merged or snapshot),
    ``duplicate_finished`` (journaled finished twice), ``lost`` (journaled finished,
    i.e. acknowledged, but absent from the merged DoE or the final snapshot),
    ``missing`` (submitted, never finished, in a completed study), ``reused_ids``
    (one id submitted for two different points), ``unknown_rows`` (DoE rows never
    submitted), ``recomputed`` (evaluations started after their job was durable; with
    a :class:`JournalWatcher`'s times, more than ``RACE_S`` after: ``raced`` counts
    those that started within it, leased before the job became durable),
    ``mismatched`` (a DoE y that no logged evaluation of that job produced).
    ``completed_copies`` counts evaluations of a job that ran to completion beyond
    its first (a re-issued copy not cancelled in time, or one that could not be: an
    in-process adapter; at-least-once execution, so not an invariant).
    """

    completed: bool
    stop_reason: str
    rows: int
    submitted: int
    failed_rows: int = 0
    evaluations: int = 0
    re_executions: int = 0
    completed_copies: int = 0
    raced: int = 0
    duplicate_rows: list[str] = field(default_factory=list)
    duplicate_finished: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    reused_ids: list[str] = field(default_factory=list)
    unknown_rows: list[str] = field(default_factory=list)
    recomputed: list[str] = field(default_factory=list)
    mismatched: list[str] = field(default_factory=list)

    def problems(self) -> list[str]:
        """One line per broken invariant (empty: the study is sound)."""
        out = [] if self.completed else ["the study did not complete (no stop reason)"]
        for name in (
            "duplicate_rows",
            "duplicate_finished",
            "lost",
            "missing",
            "reused_ids",
            "unknown_rows",
            "recomputed",
            "mismatched",
        ):
            ids = getattr(self, name)
            if ids:
                out.append(f"{name}: {sorted(set(ids))}")
        return out


def read_evaluations(path: Path | None) -> list[dict[str, Any]]:
    """The events of an evaluation log (a torn last line is dropped)."""
    return [] if path is None else read_journal(path)


def last_evaluation_events(log: Path) -> dict[int, dict[str, Any]]:
    """Evaluating process id -> its last logged event (``start`` or ``end``), from the
    evaluation log ``log`` (none yet: empty)."""
    last: dict[int, dict[str, Any]] = {}
    for e in read_evaluations(log if log.exists() else None):
        last[int(e["pid"])] = e
    return last


def audit(
    store: Path,
    evaluations_log: Path | None = None,
    finished_at: Mapping[str, float] | None = None,
) -> Audit:
    """Check a study's invariants from its store, its journal and (optionally) the
    workers' evaluation log and a :class:`JournalWatcher`'s ``times``; see :class:`Audit`."""
    import numpy as np

    from altraj.orchestrator.store import load_study, read_snapshot

    record = load_study(store)
    snapshot = read_snapshot(store)
    events = read_journal(journal_of(store))
    submitted: dict[str, set[tuple[float, ...]]] = {}
    for e in events:
        if e["event"] == "submitted":
            submitted.setdefault(str(e["job_id"]), set()).add(tuple(e["z"]))
    finished = Counter(str(e["job_id"]) for e in events if e["event"] == "finished")
    merged = Counter(r.job_id for r in record.doe)
    in_snapshot = Counter(r.job_id for r in snapshot.doe)
    completed = bool(record.stop_reason) and bool(snapshot.stop_reason)
    result = Audit(
        completed=completed,
        stop_reason=record.stop_reason,
        rows=len(record.doe),
        submitted=len(submitted),
        failed_rows=sum(not r.ok for r in record.doe),
        duplicate_rows=[j for rows in (merged, in_snapshot) for j, n in rows.items() if n > 1],
        duplicate_finished=[j for j, n in finished.items() if n > 1],
        lost=[j for j in finished if j not in merged or (completed and j not in in_snapshot)],
        missing=[j for j in submitted if j not in merged] if completed else [],
        reused_ids=[j for j, zs in submitted.items() if len(zs) > 1],
        unknown_rows=[j for j in merged if j not in submitted],
    )
    evaluations = read_evaluations(evaluations_log)
    starts = [e for e in evaluations if e["event"] == "start"]
    result.evaluations = len(starts)
    result.re_executions = len(starts) - len({e["job_id"] for e in starts})
    late = [e for e in starts if e["already_finished"]]
    if finished_at is not None:
        result.recomputed = [
            e["job_id"] for e in late if e["time"] > finished_at.get(e["job_id"], 0.0) + RACE_S
        ]
    else:
        result.recomputed = [e["job_id"] for e in late]
    result.raced = len(late) - len(result.recomputed)
    if evaluations_log is not None:
        produced: dict[str, list[list[float]]] = {}
        for e in evaluations:
            if e["event"] == "end" and e["y"] is not None:
                produced.setdefault(e["job_id"], []).append(e["y"])
        result.completed_copies = sum(len(ys) - 1 for ys in produced.values())
        result.mismatched = [
            r.job_id
            for r in record.doe
            if r.ok and not any(np.array_equal(r.y, y) for y in produced.get(r.job_id, []))
        ]
    return result


# -- the soak ----------------------------------------------------------------------------


@dataclass
class SoakCounts:
    """What the soak injected and found, summed over its rounds."""

    kills_workers: int = 0
    kills_workers_mid_job: int = 0
    kills_orchestrator: int = 0
    kills_orchestrator_in_snapshot_write: int = 0
    rounds: int = 0
    rounds_completed: int = 0
    exact_calls: int = 0
    failed_calls: int = 0
    evaluations: int = 0
    re_executions: int = 0
    raced: int = 0
    jobs_lost: int = 0
    duplicates: int = 0
    recomputed: int = 0
    problems: list[str] = field(default_factory=list)
    wall_s: float = 0.0


class Soak:
    """One round after another of an orchestrator and its workers, killed at random."""

    def __init__(self, args: argparse.Namespace, workdir: Path) -> None:
        self.args = args
        self.workdir = workdir
        self.rng = random.Random(args.seed)
        self.counts = SoakCounts()
        self.env = dict(os.environ, ZENOH_LOG="error")
        self.procs: list[subprocess.Popen[bytes]] = []

    def _spawn(self, cmd: list[str], log_name: str) -> subprocess.Popen[bytes]:
        with (
            open(self.workdir / f"{log_name}.out", "ab") as out,
            open(self.workdir / f"{log_name}.err", "ab") as err,
        ):
            proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err, env=self.env
            )
        self.procs.append(proc)
        return proc

    def run(self) -> SoakCounts:
        start = time.monotonic()
        try:
            while self.counts.kills_workers + self.counts.kills_orchestrator < self.args.kills:
                self._round()
        finally:
            stop_processes([p for p in self.procs if p.poll() is None], grace_s=10.0)
        self.counts.wall_s = time.monotonic() - start
        return self.counts

    def _round(self) -> None:
        a, c = self.args, self.counts
        c.rounds += 1
        name = f"soak{c.rounds}"
        out = self.workdir / f"{name}.h5"
        log = self.workdir / f"{name}.evaluations"
        config = write_study_config(
            self.workdir / f"{name}.toml", budget=a.budget, mode=a.mode, t_final_s=a.t_final
        )
        adapter = write_adapter_config(
            self.workdir / f"{name}-adapter.toml", evaluations_log=log, store=out
        )
        from altraj.orchestrator.commands.run import free_port

        endpoint = f"tcp/127.0.0.1:{free_port()}"
        orch = self._spawn(orchestrator_command(name, out, endpoint, config=config), name)
        self._wait_for_store(orch, out)
        watcher = JournalWatcher(journal_of(out))
        workers = {
            f"{name}-w{i}": self._spawn(
                worker_command(name, endpoint, f"{name}-w{i}", adapter, a.cost), f"{name}-w{i}"
            )
            for i in range(a.workers)
        }
        finished_at_start = _finished_count(out)
        while c.kills_workers + c.kills_orchestrator < a.kills and orch.poll() is None:
            time.sleep(self.rng.uniform(a.min_interval, a.max_interval))
            if orch.poll() is not None:
                break
            if self.rng.random() < a.orchestrator_share:
                # only once this run has recorded something (else a loop of kills during
                # start-up would never progress), then at a random moment of its work
                if not self._wait_for_progress(orch, out, finished_at_start):
                    break
                time.sleep(self.rng.uniform(0.0, a.max_interval))
                if orch.poll() is not None:
                    break
                orch.kill()
                orch.wait()
                c.kills_orchestrator += 1
                tmp = out.with_name(out.name + ".tmp")
                c.kills_orchestrator_in_snapshot_write += tmp.exists()
                orch = self._spawn(orchestrator_command(name, out, endpoint, resume=True), name)
                self._wait_for_store(orch, out)
                finished_at_start = _finished_count(out)
            else:
                busy = _busy_pids(log)  # prefer a worker in the middle of a job
                in_job = sorted(w for w, p in workers.items() if p.pid in busy)
                worker_id = self.rng.choice(in_job or sorted(workers))
                victim = workers[worker_id]
                victim.kill()
                victim.wait()
                c.kills_workers += 1
                c.kills_workers_mid_job += victim.pid in busy
                workers[worker_id] = self._spawn(
                    worker_command(name, endpoint, worker_id, adapter, a.cost), worker_id
                )
            _progress(c, a.kills)
        try:
            orch.wait(STUDY_FINISH_S)
        except subprocess.TimeoutExpired:
            c.problems.append(f"{name}: did not complete within {STUDY_FINISH_S:g} s")
        stop_processes(list(workers.values()), grace_s=10.0)
        watcher.stop()
        self._account(name, out, log, watcher.times)

    def _wait_for_progress(self, orch: subprocess.Popen[bytes], out: Path, finished: int) -> bool:
        """Wait until the journal holds more than ``finished`` results; False if the
        orchestrator exited (its study is complete) first."""
        deadline = time.monotonic() + STUDY_FINISH_S
        while _finished_count(out) <= finished:
            if orch.poll() is not None or time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def _wait_for_store(self, orch: subprocess.Popen[bytes], out: Path) -> None:
        deadline = time.monotonic() + ORCHESTRATOR_START_S
        while not out.exists() and orch.poll() is None:
            if time.monotonic() > deadline:
                raise RuntimeError(f"orchestrator did not create {out}")
            time.sleep(0.05)

    def _account(self, name: str, out: Path, log: Path, finished_at: dict[str, float]) -> None:
        c = self.counts
        result = audit(out, log, finished_at)
        c.rounds_completed += result.completed
        c.exact_calls += result.rows
        c.failed_calls += result.failed_rows
        c.evaluations += result.evaluations
        c.re_executions += result.re_executions
        c.raced += result.raced
        c.jobs_lost += len(set(result.lost) | set(result.missing))
        c.duplicates += len(set(result.duplicate_rows) | set(result.duplicate_finished))
        c.recomputed += len(result.recomputed)
        c.problems += [f"{name}: {p}" for p in result.problems()]


def _finished_count(store: Path) -> int:
    return sum(e["event"] == "finished" for e in read_journal(journal_of(store)))


def _busy_pids(log: Path) -> set[int]:
    """Worker pids whose last logged evaluation started and has not ended."""
    return {pid for pid, e in last_evaluation_events(log).items() if e["event"] == "start"}


def _progress(c: SoakCounts, target: int) -> None:
    print(
        f"kills {c.kills_workers + c.kills_orchestrator}/{target} "
        f"(workers {c.kills_workers}, orchestrator {c.kills_orchestrator}), round {c.rounds}",
        file=sys.stderr,
        flush=True,
    )


SCENARIO_NAMES = (
    "router-flaps",
    "phantom-pulls",
    "forged-results",
    "two-orchestrators",
    "orchestrator-kills",
    "reissue-cancel",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``altraj bench faults``."""
    parser.add_argument(
        "--scenario",
        choices=["soak", *SCENARIO_NAMES, "all"],
        default="soak",
        help="soak: random worker/orchestrator SIGKILLs (default); the others inject one "
        "fault kind --kills times into one short study (altraj.bench.fault_scenarios); "
        "all: every scenario, one fault table",
    )
    parser.add_argument(
        "--pulls", type=int, default=3000, help="phantom-pulls: pulls in the burst (default 3000)"
    )
    parser.add_argument("--kills", type=int, default=100, help="kills to inject (default 100)")
    parser.add_argument("--workers", type=int, default=4, help="worker processes (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill schedule")
    parser.add_argument(
        "--budget", type=int, default=120, help="exact calls per study round (default 120)"
    )
    parser.add_argument("--mode", choices=["sync", "async"], default="async", help="study mode")
    parser.add_argument(
        "--t-final", type=float, default=120.0, help="trajectory length [s] (default 120)"
    )
    parser.add_argument(
        "--cost", type=float, default=0.3, help="seconds per exact call (default 0.3)"
    )
    parser.add_argument(
        "--orchestrator-share",
        type=float,
        default=0.2,
        help="probability that a kill hits the orchestrator (default 0.2)",
    )
    parser.add_argument("--min-interval", type=float, default=0.3, help="seconds between kills")
    parser.add_argument("--max-interval", type=float, default=2.0, help="seconds between kills")
    parser.add_argument("--dir", type=Path, help="keep the stores and logs here (default: temp)")
    parser.add_argument("--json", action="store_true", help="print the counts as JSON")


def run(args: argparse.Namespace) -> int:
    """Run the soak; prints the counts; exit status 1 if any invariant broke."""
    from altraj.bench.timing import machine

    if args.kills < 0 or args.workers < 1 or not 0 <= args.orchestrator_share <= 1:
        raise SystemExit("--kills >= 0, --workers >= 1, --orchestrator-share in [0, 1]")
    if args.scenario != "soak":
        from altraj.bench.fault_scenarios import print_table, run_scenarios

        rows = run_scenarios(args)
        print_table(rows, args.json, {"machine": machine(), "command": " ".join(sys.argv)})
        return 0
    with tempfile.TemporaryDirectory(prefix="altraj-faults-") as tmp:
        workdir = args.dir or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        counts = Soak(args, workdir).run()
    report = {"machine": machine(), "command": " ".join(sys.argv), **asdict(counts)}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        c = counts
        print(
            f"kills injected: {c.kills_workers + c.kills_orchestrator} "
            f"(workers {c.kills_workers}, {c.kills_workers_mid_job} mid-job; orchestrator "
            f"{c.kills_orchestrator}, {c.kills_orchestrator_in_snapshot_write} during a "
            f"snapshot write)\n"
            f"studies completed: {c.rounds_completed}/{c.rounds}; exact calls {c.exact_calls} "
            f"({c.failed_calls} failed); "
            f"evaluations {c.evaluations} ({c.re_executions} re-executions of unfinished jobs, "
            f"{c.raced} leased just before a pre-restart result finished them)\n"
            f"jobs lost: {c.jobs_lost}; duplicates: {c.duplicates}; recomputed: {c.recomputed}; "
            f"wall {c.wall_s:.0f} s"
        )
        for problem in c.problems:
            print(f"  problem: {problem}")
    return 1 if counts.problems else 0
