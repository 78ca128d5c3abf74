"""Helpers of the fault tests: real ``altraj`` processes on top of tests/zenoh's Cluster.

:class:`FaultCluster` extends :class:`zenoh_cluster.Cluster` (free loopback
endpoint, per-process stderr files, SIGKILL of every process at teardown) with
the real ``altraj orchestrator`` and ``altraj worker`` processes of one study,
run with the audited adapter of :mod:`altraj.bench.faults`, so that each evaluation is
logged. :func:`assert_invariants` is the check every fault test ends with.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh
from zenoh_cluster import Cluster, wait_for

from altraj.bench.faults import (
    Audit,
    JournalWatcher,
    audit,
    journal_of,
    orchestrator_command,
    read_evaluations,
    worker_command,
    write_adapter_config,
    write_study_config,
)
from altraj.orchestrator.journal import read_journal

HERE = Path(__file__).resolve().parent
STUDY_TIMEOUT_S = 90.0  # a short study on 2 cores ends well within this
# ALTRAJ_FAULTS=full: the fault tests inject the full counts (3 router flaps,
# 2 mid-job orchestrator kills...); by default (CI) a short variant of each
FULL = os.environ.get("ALTRAJ_FAULTS") == "full"


def assert_invariants(
    store_path: Path,
    evaluations_log: Path | None,
    finished_at: Mapping[str, float] | None = None,
) -> Audit:
    """The end state of every fault test: the study completed (stop reason set in the
    store), DoE rows unique by job id, every journaled (acknowledged) evaluation in
    the DoE and the final snapshot, every submitted job finished exactly once, and no
    evaluation started on a job already durable (from the workers' evaluation log;
    with ``finished_at``, a :class:`altraj.bench.faults.JournalWatcher`'s times, the few-ms
    race of a lease given just before a pre-restart result arrived is allowed)."""
    result = audit(store_path, evaluations_log, finished_at)
    assert result.problems() == [], "\n".join(result.problems())
    return result


class FaultCluster(Cluster):
    """One study (``study``) served by real altraj processes; see the module docstring."""

    def __init__(self, tmp: Path, study: str = "f1") -> None:
        super().__init__(tmp)
        self.study = study
        self.store = tmp / f"{study}.h5"
        self.evaluations = tmp / f"{study}.evaluations"
        self.config_path = tmp / f"{study}.toml"
        self.adapter_config = write_adapter_config(
            tmp / f"{study}-adapter.toml", evaluations_log=self.evaluations, store=self.store
        )
        self.runs: list[subprocess.Popen[bytes]] = []
        self.workers: dict[str, subprocess.Popen[bytes]] = {}
        self.watcher = JournalWatcher(journal_of(self.store))

    def kill_all(self) -> None:
        """Stop the journal watcher, then SIGKILL every process left (Cluster)."""
        self.watcher.stop()
        super().kill_all()

    # -- processes -------------------------------------------------------------------

    def configure(self, **options: Any) -> Path:
        """Write the study's TOML (:func:`altraj.bench.faults.write_study_config` options)."""
        return write_study_config(self.config_path, **options)

    def start_study(
        self,
        *extra: str,
        resume: bool = False,
        lease_s: float | None = None,
        listen: str | None = None,
        connect: Sequence[str] = (),
    ) -> subprocess.Popen[bytes]:
        """Start (or, ``resume``, restart) ``altraj orchestrator`` on this study's store."""
        if not self.config_path.exists():
            self.configure()
        cmd = orchestrator_command(
            self.study,
            self.store,
            listen or self.endpoint,
            config=self.config_path,
            resume=resume,
            lease_s=lease_s,
            connect=connect,
        )
        name = f"{self.study}-orchestrator-{len(self.runs)}"
        proc = self.start([*cmd, *extra], name)
        self.runs.append(proc)
        self.orchestrator = proc
        return proc

    def start(self, cmd: list[str], name: str) -> subprocess.Popen[bytes]:
        """Any command as a process of this cluster: stdout piped, stderr in ``name``.err,
        SIGKILLed at teardown."""
        return self._spawn(cmd, name, stdout=subprocess.PIPE)

    def ask(self, session: zenoh.Session, key: str, payload: bytes, timeout: float = 30.0) -> bytes:
        """The first good reply to a get on ``key``, retried until the orchestrator serves."""
        found: list[bytes] = []

        def answered() -> bool:
            for reply in session.get(key, payload=payload, timeout=5.0):
                if reply.ok is not None:
                    found.append(reply.ok.payload.to_bytes())
                    return True
            return False

        wait_for(answered, timeout, f"an answer on {key}")
        return found[0]

    def worker_command_for(
        self, worker_id: str, cost_s: float = 0.1, connect: str | None = None
    ) -> list[str]:
        """The ``altraj worker`` command line (audited representative model) of this study."""
        return worker_command(
            self.study, connect or self.endpoint, worker_id, self.adapter_config, cost_s
        )

    def start_model_worker(
        self, worker_id: str, cost_s: float = 0.1, connect: str | None = None
    ) -> subprocess.Popen[bytes]:
        """Start ``altraj worker`` (audited representative model) for this study."""
        proc = self._spawn(self.worker_command_for(worker_id, cost_s, connect), worker_id)
        self.workers[worker_id] = proc
        return proc

    def finish(self, timeout: float = STUDY_TIMEOUT_S) -> dict[str, Any]:
        """Wait for the current orchestrator to exit 0; its ``--json`` summary."""
        proc = self.runs[-1]
        try:
            out, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"study not done in {timeout:g} s:\n{self.run_log()}") from None
        assert proc.returncode == 0, self.run_log()
        return json.loads(out)

    def run_log(self, index: int = -1) -> str:
        """The stderr of one orchestrator run (the last by default)."""
        return self.log(f"{self.study}-orchestrator-{range(len(self.runs))[index]}")

    # -- what happened -----------------------------------------------------------------

    def finished_ids(self) -> list[str]:
        """Job ids journaled finished, in journal order (across runs)."""
        events = read_journal(journal_of(self.store))
        return [str(e["job_id"]) for e in events if e["event"] == "finished"]

    def alive(self) -> bool:
        """True while the current orchestrator runs; fails the test at once if it died."""
        proc = self.runs[-1]
        assert proc.poll() in (None, 0), f"orchestrator exited {proc.returncode}:\n{self.run_log()}"
        return proc.returncode is None

    def wait_finished(self, n: int, timeout: float = 60.0) -> None:
        """Wait until at least ``n`` jobs are journaled finished."""
        wait_for(
            lambda: self.alive() and len(self.finished_ids()) >= n, timeout, f"{n} finished jobs"
        )

    def evaluations_log(self) -> list[dict[str, Any]]:
        """The workers' evaluation events (``start`` / ``end``)."""
        return read_evaluations(self.evaluations if self.evaluations.exists() else None)

    def busy(self) -> dict[int, str]:
        """Worker pid -> job id of the evaluation it has started and not ended."""
        last: dict[int, dict[str, Any]] = {}
        for event in self.evaluations_log():
            last[int(event["pid"])] = event
        return {pid: e["job_id"] for pid, e in last.items() if e["event"] == "start"}

    def busy_workers(self) -> dict[str, str]:
        """Worker id -> job id, for the current worker processes in the middle of a job."""
        busy = self.busy()
        return {w: busy[p.pid] for w, p in self.workers.items() if p.pid in busy}

    def wait_busy(self, worker_id: str | None = None, timeout: float = 30.0) -> dict[str, str]:
        """Wait until worker ``worker_id`` (None: any) is in the middle of a job;
        :meth:`busy_workers` then (with just ``worker_id`` if given)."""

        def busy() -> dict[str, str]:
            now = self.busy_workers()
            return now if worker_id is None else {k: v for k, v in now.items() if k == worker_id}

        what = f"{worker_id or 'a worker'} to start a job"
        wait_for(lambda: self.alive() and bool(busy()), timeout, what)
        return busy()

    def start_router(self, endpoint: str) -> subprocess.Popen[bytes]:
        """A standalone router (``router.py``) listening on ``endpoint``, once it is up."""
        name = f"router-{sum('router.py' in ' '.join(map(str, p.args)) for p in self.procs)}"
        proc = self.start([sys.executable, str(HERE / "router.py"), endpoint], name)
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.strip() == b"READY", (line, self.log(name))
        return proc
