"""Helpers of the Zenoh tests: free loopback ports, the test orchestrator, workers.

The fixture is in conftest.py. Every process runs on 127.0.0.1 only, is bounded
in time and killed for real (SIGKILL) if a test leaves it behind.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from altraj.common.keys import StudyKeys
from altraj.common.messages import Message
from altraj.common.session import client_transport, open_session, router_transport
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig
from altraj.orchestrator.evaluator import EvaluationResult

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
ENV = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{HERE}")
FAKE_ADAPTER = "zenoh_fake_adapter:make"


class ResultQuery:
    """What the dispatcher's results handler uses of a ``zenoh.Query`` (payload, reply,
    drop), to hand it a batch of results as its results thread would."""

    def __init__(self, result: Message) -> None:
        self.payload = zenoh.ZBytes(result.encode())
        self.replies: list[bytes] = []

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append(payload)

    def reply_err(self, payload: bytes) -> None:
        raise AssertionError(f"result refused: {payload!r}")

    def drop(self) -> None:
        pass


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@contextmanager
def serving_one_job(
    keys: StudyKeys, z: list[float], config: DispatcherConfig | None = None
) -> Iterator[tuple[Dispatcher, zenoh.Session, list[EvaluationResult]]]:
    """A dispatcher on a loopback router serving one job, x at z, with what it records,
    and a client session that holds worker a's liveliness token; all closed after."""
    endpoint = free_endpoint()
    router = open_session(router_transport((endpoint,)))
    recorded: list[EvaluationResult] = []
    dispatcher = Dispatcher(router, keys.study, record=recorded.extend, config=config)
    dispatcher.submit("x", z)
    dispatcher.start()
    client = open_session(client_transport((endpoint,)))
    token = client.liveliness().declare_token(keys.worker("a"))
    try:
        yield dispatcher, client, recorded
    finally:
        token.undeclare()
        client.close()
        dispatcher.close()
        router.close()


def wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


class Cluster:
    """Starts the test orchestrator and workers; kills whatever is left at teardown."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.endpoint = free_endpoint()
        self.procs: list[subprocess.Popen[bytes]] = []
        self.summary_path = tmp / "summary.json"
        self.orchestrator: subprocess.Popen[bytes] | None = None
        self.sessions: list[zenoh.Session] = []

    def start_orchestrator(self, *args: str, studies: tuple[str, ...] = ("s1",)) -> None:
        cmd = [sys.executable, str(HERE / "harness_orchestrator.py"), "--listen", self.endpoint]
        cmd += [a for s in studies for a in ("--study", s)]
        cmd += ["--out", str(self.summary_path), *args]
        proc = self._spawn(cmd, "orchestrator", stdout=subprocess.PIPE)
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.strip() == b"READY", (line, (self.tmp / "orchestrator.err").read_text())
        self.orchestrator = proc

    def start_worker(
        self, worker_id: str, *args: str, study: str = "s1"
    ) -> subprocess.Popen[bytes]:
        cmd = [
            sys.executable,
            "-m",
            "altraj.worker.service",
            "--study",
            study,
            "--connect",
            self.endpoint,
        ]
        cmd += ["--adapter", FAKE_ADAPTER, "--id", worker_id, "-v", *args]
        return self._spawn(cmd, worker_id)

    def _spawn(self, cmd: list[str], name: str, **kw: object) -> subprocess.Popen[bytes]:
        err = open(self.tmp / f"{name}.err", "wb")  # noqa: SIM115  (closed with the process)
        proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stderr=err, **kw)  # type: ignore[call-overload]
        self.procs.append(proc)
        return proc

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.err").read_text()

    def summary(self, timeout: float = 30.0) -> dict:
        assert self.orchestrator is not None
        self.orchestrator.wait(timeout)
        assert self.orchestrator.returncode == 0, self.log("orchestrator")
        return json.loads(self.summary_path.read_text())

    def open_client(self) -> zenoh.Session:
        """A Zenoh client session of the test process, closed at teardown."""
        session = open_session(client_transport((self.endpoint,)))
        self.sessions.append(session)
        return session

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.kill_all()

    def kill_all(self) -> None:
        for session in self.sessions:
            session.close()
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
                proc.wait(5)


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    """A :class:`Cluster` in ``tmp_path``; whatever is left is killed at teardown.
    Conftests that want it import it (pytest finds fixtures in a conftest's names)."""
    with Cluster(tmp_path) as c:
        yield c
