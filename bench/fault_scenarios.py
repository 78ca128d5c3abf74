"""``altraj bench faults --scenario ...``: the hostile and transport faults of issue 13.

Each scenario runs one short study with real ``altraj orchestrator`` and ``altraj
worker`` processes on 127.0.0.1 (the audited adapter of :mod:`altraj.bench.faults`),
injects one kind of fault ``--kills`` times (or in one burst) and returns a
:class:`FaultRow`: what was injected and what the study lost, duplicated,
recomputed or failed, from :func:`altraj.bench.faults.audit`.

* ``router-flaps``: a standalone router (this module run as ``router ENDPOINT``)
  SIGKILLed while the workers are in the middle of jobs, restarted after 1 s;
* ``phantom-pulls``: a burst of pulls from a session with no liveliness token;
* ``forged-results``: a client pulls a job, then posts results under made-up
  leases and other workers' ids, and replays its honest result;
* ``two-orchestrators``: a second orchestrator started (``--resume``) on the store of
  a running one, on another port, with half the workers connected to it;
* ``orchestrator-kills``: the orchestrator SIGKILLed while workers are in long jobs,
  resumed at once;
* ``reissue-cancel``: a worker frozen (SIGSTOP) in the middle of a job until the job
  is re-issued to another worker, then thawed so that its original result lands while
  the copy computes; the copy should be cancelled, not computed to completion.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from altraj.bench.faults import (
    audit,
    journal_of,
    last_evaluation_events,
    orchestrator_command,
    worker_command,
    write_adapter_config,
    write_study_config,
)
from altraj.common.processes import proc_stat, python_command, stop_processes

SCENARIO_TIMEOUT_S = 180.0  # a scenario's study that has not completed by then "stalled"


@dataclass
class FaultRow:
    """One line of the fault table."""

    fault: str
    injected: int
    completed: bool = False
    lost: int = 0
    duplicated: int = 0
    recomputed: int = 0  # evaluations run again although one had finished, or durable
    completed_copies: int = 0  # evaluations of a job run to completion beyond its first
    failed: int = 0
    wall_s: float = 0.0
    notes: dict[str, Any] = field(default_factory=dict)


class Run:
    """One study with its processes, in ``workdir``; everything is killed at the end."""

    def __init__(self, workdir: Path, name: str, args: argparse.Namespace) -> None:
        from altraj.orchestrator.commands.run import free_port

        self.dir, self.name, self.args = workdir, name, args
        self.store = workdir / f"{name}.h5"
        self.log = workdir / f"{name}.evaluations"
        self.config = write_study_config(
            workdir / f"{name}.toml", budget=args.budget, mode="sync", t_final_s=args.t_final,
            initial_points=min(args.budget, 12),
        )  # fmt: skip
        self.adapter = write_adapter_config(
            workdir / f"{name}-adapter.toml", evaluations_log=self.log, store=self.store
        )
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.worker_ids: dict[int, str] = {}  # pid -> worker id of the workers started
        self.env = dict(os.environ, ZENOH_LOG="error")
        self.started = time.monotonic()

    def spawn(self, cmd: list[str], tag: str) -> subprocess.Popen[bytes]:
        with open(self.dir / f"{self.name}-{tag}.err", "ab") as err:
            proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err, env=self.env
            )
        self.procs.append(proc)
        return proc

    def orchestrator(
        self,
        *extra: str,
        resume: bool = False,
        listen: str | None = None,
        connect: tuple[str, ...] = (),
    ) -> subprocess.Popen[bytes]:
        cmd = orchestrator_command(
            self.name, self.store, listen or self.endpoint, config=self.config, resume=resume,
            connect=connect,
        )  # fmt: skip
        return self.spawn([*cmd, *extra], f"orchestrator-{len(self.procs)}")

    def workers(self, n: int, *extra: str, connect: str | None = None, tag: str = "w") -> None:
        for i in range(n):
            cmd = worker_command(
                self.name, connect or self.endpoint, f"{tag}{i}", self.adapter, self.args.cost
            )
            self.worker_ids[self.spawn([*cmd, *extra], f"{tag}{i}").pid] = f"{tag}{i}"

    def client(self, endpoint: str | None = None) -> Any:
        from altraj.common.session import client_transport, open_session

        return open_session(client_transport((endpoint or self.endpoint,)))

    def evaluating(self) -> dict[int, dict[str, Any]]:
        """Evaluating process id -> its ``start`` event, for the evaluations started and
        not ended by a process that still exists (a killed one never logs its end)."""
        return {
            pid: e
            for pid, e in last_evaluation_events(self.log).items()
            if e["event"] == "start" and Path(f"/proc/{pid}").exists()
        }

    def busy(self) -> int:
        """Workers in the middle of an evaluation now."""
        return len(self.evaluating())

    def wait(self, predicate: Callable[[], bool], timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def finish(self, orch: subprocess.Popen[bytes], row: FaultRow) -> FaultRow:
        """Wait for ``orch`` (bounded), stop everything, audit the store into ``row``."""
        left = SCENARIO_TIMEOUT_S - (time.monotonic() - self.started)
        try:
            orch.wait(max(left, 1.0))
        except subprocess.TimeoutExpired:
            row.notes["stalled"] = f"not complete after {SCENARIO_TIMEOUT_S:g} s"
        stop_processes([p for p in self.procs if p.poll() is None], grace_s=5.0)
        result = audit(self.store, self.log)
        row.completed = result.completed
        row.lost = len(set(result.lost) | set(result.missing))
        row.duplicated = len(set(result.duplicate_rows) | set(result.duplicate_finished))
        row.recomputed = len(result.recomputed) + result.re_executions
        row.completed_copies = result.completed_copies
        row.failed = result.failed_rows
        row.wall_s = round(time.monotonic() - self.started, 1)
        row.notes["evaluations"] = result.evaluations
        logs = [
            p.read_text(errors="replace") for p in self.dir.glob(f"{self.name}-orchestrator-*.err")
        ]
        for verdict in ("rejected", "duplicate"):
            row.notes[f"{verdict}_results"] = sum(log.count(f"{verdict} result") for log in logs)
        return row


def router_flaps(run: Run) -> FaultRow:
    """SIGKILL the standalone router while workers compute; restart it 1 s later."""
    from altraj.orchestrator.commands.run import free_port

    row = FaultRow("router flap (down 1 s, mid-job)", 0)
    router_cmd = python_command("-m", "altraj.bench.fault_scenarios", "router", run.endpoint)
    router = run.spawn(router_cmd, "router")
    assert router.stdout is not None and router.stdout.readline().strip() == b"READY"
    orch = run.orchestrator(listen=f"tcp/127.0.0.1:{free_port()}", connect=(run.endpoint,))
    run.workers(run.args.workers)
    for _ in range(run.args.kills):
        if not run.wait(lambda: orch.poll() is not None or run.busy() == run.args.workers):
            break
        if orch.poll() is not None:
            break
        router.kill()
        router.wait()
        row.injected += 1
        time.sleep(1.0)
        router = run.spawn(router_cmd, "router")
        assert router.stdout is not None and router.stdout.readline().strip() == b"READY"
        time.sleep(run.args.cost)
    return run.finish(orch, row)


def phantom_pulls(run: Run) -> FaultRow:
    """A burst of pulls under made-up worker ids from one session without a token."""
    from altraj.common.keys import StudyKeys
    from altraj.common.messages import MAX_PAYLOAD_BYTES, Job, JobRequest, decode_job_reply

    row = FaultRow("phantom pulls (no token, one burst)", run.args.pulls)
    orch = run.orchestrator()
    keys = StudyKeys(run.name)
    time.sleep(3.0)
    with run.client() as session:
        handlers = [
            session.get(keys.jobs, payload=JobRequest(worker_id=f"ph{i}").encode(), timeout=10.0)
            for i in range(run.args.pulls)
        ]
        run.workers(run.args.workers)
        taken = 0
        for handler in handlers:
            for reply in handler:
                if reply.ok is not None:
                    taken += isinstance(decode_job_reply(reply.ok.payload.to_bytes()), Job)
        sizes = [
            len(r.ok.payload.to_bytes())
            for r in session.get(keys.status, timeout=5.0)
            if r.ok is not None
        ]
    row.notes["jobs_given_to_phantoms"] = taken
    row.notes["status_bytes"] = sizes[0] if sizes else "no answer"
    row.notes["status_cap_bytes"] = MAX_PAYLOAD_BYTES
    return run.finish(orch, row)


def forged_results(run: Run) -> FaultRow:
    """A client "forger" pulls ``--kills`` jobs before the workers start, then, for each,
    posts three forged results (made-up lease with another worker's id, its lease under
    another worker's id, a made-up lease under its own id), its own result, and a replay."""
    from altraj.common.keys import StudyKeys
    from altraj.common.messages import Ack, Job, JobRequest, Result, decode, decode_job_reply

    row = FaultRow("forged / replayed results", 0)
    orch = run.orchestrator()
    keys = StudyKeys(run.name)
    accepted = 0
    with run.client() as session:
        token = session.liveliness().declare_token(keys.worker("forger"))

        def ask(key: str, payload: bytes) -> bytes | None:
            for reply in session.get(key, payload=payload, timeout=5.0):
                if reply.ok is not None:
                    return bytes(reply.ok.payload.to_bytes())
            return None

        run.wait(lambda: ask(keys.status, b"") is not None)
        jobs = []
        for _ in range(run.args.kills):  # the next pull ends the previous lease: note them
            data = ask(keys.jobs, JobRequest(worker_id="forger").encode())
            job = None if data is None else decode_job_reply(data)
            if isinstance(job, Job):
                jobs.append(job)
        run.workers(run.args.workers)
        for job in jobs:
            honest = Result(
                job_id=job.job_id, lease_id=job.lease_id, worker_id="forger", attempt=job.attempt,
                z=job.z, y=(0.1, 0.2, 0.3, 0.4), wall_s=0.0,
            )  # fmt: skip
            forged = [
                honest.model_copy(update={"lease_id": "00000000.1", "worker_id": "w0"}),
                honest.model_copy(update={"worker_id": "w1"}),
                honest.model_copy(update={"lease_id": "f" * 32}),
            ]
            for result in forged:
                row.injected += 1
                data = ask(keys.results, result.encode())
                accepted += data is not None and decode(Ack, data).status == "accepted"
            ask(keys.results, honest.encode())  # under its own lease: may be recorded
            row.injected += 1
            data = ask(keys.results, honest.encode())  # a replay
            accepted += data is not None and decode(Ack, data).status == "accepted"
        token.undeclare()
    row.notes["forged_or_replayed_accepted"] = accepted
    return run.finish(orch, row)


def two_orchestrators(run: Run) -> FaultRow:
    """A second orchestrator on the same store (another port), half the workers on it."""
    from altraj.orchestrator.commands.run import free_port

    row = FaultRow("second orchestrator on the store", 1)
    first = run.orchestrator()
    run.wait(lambda: journal_of(run.store).exists())
    time.sleep(2.0)
    other = f"tcp/127.0.0.1:{free_port()}"
    start = time.monotonic()
    second = run.orchestrator(resume=True, listen=other)
    half = max(1, run.args.workers // 2)
    run.workers(half, tag="a")
    run.workers(half, connect=other, tag="b")
    try:
        code = second.wait(10.0)
        row.notes["second_exit"] = f"{code} after {time.monotonic() - start:.1f} s"
    except subprocess.TimeoutExpired:
        row.notes["second_exit"] = "still running after 10 s"
    return run.finish(first, row)


def orchestrator_kills(run: Run) -> FaultRow:
    """SIGKILL the orchestrator while every worker is in a job; resume at once."""
    row = FaultRow("orchestrator kill (mid-job) + resume", 0)
    orch = run.orchestrator()
    run.workers(run.args.workers)
    for _ in range(run.args.kills):
        if not run.wait(lambda o=orch: o.poll() is not None or run.busy() == run.args.workers):
            break
        if orch.poll() is not None:
            break
        time.sleep(min(0.5, run.args.cost / 2))
        orch.kill()
        orch.wait()
        row.injected += 1
        orch = run.orchestrator(resume=True)
    return run.finish(orch, row)


def reissue_cancel(run: Run) -> FaultRow:
    """Freeze (SIGSTOP) a worker in the middle of a job until the orchestrator gives
    the job up (``--reconnect-grace 1``) and another worker starts a copy; then thaw
    it: its evaluation ran on in its child process, so its original result lands while
    the copy computes. The workers run the audited model in a killable child
    (``--job-timeout``), so a cancelled copy ends without its ``end`` line; a copy
    computed to completion counts in ``completed_copies``. Needs jobs of a few
    seconds (``--cost 4``): a copy shorter than the thawed worker's reconnection
    completes before the original lands."""
    from altraj.orchestrator.store import load_study

    row = FaultRow("job re-issued, original result lands (frozen worker)", 0)
    frozen: dict[str, str] = {}  # job id -> the frozen worker's id
    orch = run.orchestrator("--reconnect-grace", "1")
    run.workers(run.args.workers, "--job-timeout", repr(max(60.0, 20 * run.args.cost)))
    while row.injected < run.args.kills and orch.poll() is None:
        finished = _finished_ids(run)
        first_tries = [
            (pid, e["job_id"])
            for pid, e in run.evaluating().items()
            if e["attempt"] == 1 and e["job_id"] not in finished
        ]  # not a copy: the frozen worker would miss its cancel and finish it meanwhile
        if not first_tries:
            time.sleep(0.1)
            continue
        child, job_id = first_tries[0]
        try:
            worker = _parent_pid(child)
        except OSError:  # it ended meanwhile: try another
            continue
        os.kill(worker, signal.SIGSTOP)
        try:
            copied = run.wait(
                lambda j=job_id, c=child: orch.poll() is not None or _copy_of(run, j, c)
            )
        finally:
            os.kill(worker, signal.SIGCONT)
        if orch.poll() is not None or not copied:
            break
        row.injected += 1  # a copy runs while the original result is on its way
        frozen[job_id] = run.worker_ids.get(worker, "?")
        run.wait(lambda j=job_id: orch.poll() is not None or j in _finished_ids(run), 30.0)
    run.finish(orch, row)
    by = {r.job_id: r.worker for r in load_study(run.store).doe if r.job_id in frozen}
    row.notes["original_recorded"] = sum(by.get(j) == w for j, w in frozen.items())
    row.notes["copy_recorded"] = sum(j in by and by[j] != w for j, w in frozen.items())
    return row


def _copy_of(run: Run, job_id: str, original: int) -> bool:
    """True once a process other than ``original`` started evaluating ``job_id``."""
    return any(e["job_id"] == job_id and pid != original for pid, e in run.evaluating().items())


def _finished_ids(run: Run) -> set[str]:
    """The ids of the jobs the study's journal records finished so far."""
    from altraj.orchestrator.journal import read_journal

    journal = journal_of(run.store)
    events = read_journal(journal) if journal.exists() else []
    return {e["job_id"] for e in events if e["event"] == "finished"}


def _parent_pid(pid: int) -> int:
    """The parent of process ``pid`` (Linux /proc): the worker of an isolated child."""
    return int(proc_stat(pid)[1])


SCENARIOS: dict[str, Callable[[Run], FaultRow]] = {
    "router-flaps": router_flaps,
    "phantom-pulls": phantom_pulls,
    "forged-results": forged_results,
    "two-orchestrators": two_orchestrators,
    "orchestrator-kills": orchestrator_kills,
    "reissue-cancel": reissue_cancel,
}


def run_scenarios(args: argparse.Namespace) -> list[FaultRow]:
    """Run the scenarios named by ``args.scenario`` ("all": every one), one study each."""
    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    rows = []
    with tempfile.TemporaryDirectory(prefix="altraj-faults-") as tmp:
        workdir = args.dir or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        for name in names:
            print(f"scenario {name} ...", file=sys.stderr, flush=True)
            run = Run(workdir, name.replace("-", ""), args)
            try:
                rows.append(SCENARIOS[name](run))
            finally:  # a scenario that failed half-way leaves no process behind
                stop_processes([p for p in run.procs if p.poll() is None], grace_s=5.0)
    return rows


def print_table(rows: list[FaultRow], as_json: bool, report: dict[str, Any]) -> None:
    """The fault table (markdown) or the rows as JSON."""
    if as_json:
        print(json.dumps({**report, "rows": [asdict(r) for r in rows]}, indent=2))
        return
    print(
        "| fault | injected | completed | lost | duplicated | recomputed "
        "| computed to completion twice | failed | notes |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        notes = ", ".join(f"{k} {v}" for k, v in r.notes.items())
        print(
            f"| {r.fault} | {r.injected} | {'yes' if r.completed else 'NO'} | {r.lost} | "
            f"{r.duplicated} | {r.recomputed} | {r.completed_copies} | {r.failed} | "
            f"{notes}; wall {r.wall_s} s |"
        )


def router_main(endpoint: str) -> int:
    """A standalone router on ``endpoint`` until SIGTERM/SIGINT (or SIGKILL)."""
    import signal

    from altraj.common.session import open_session, router_transport

    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda _s, _f: stop.set())
    session = open_session(router_transport((endpoint,)))
    try:
        print("READY", flush=True)
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["router"]:
        raise SystemExit(router_main(sys.argv[2]))
    raise SystemExit("usage: python -m altraj.bench.fault_scenarios router ENDPOINT")
