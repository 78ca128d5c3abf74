"""Helpers and fixtures of the security tests: a throwaway PKI, a password file, a study.

Certificates are made with the ``openssl`` command into a temporary folder
(never deploy/tls/): one CA signs the router's certificate (SAN IP:127.0.0.1)
and the clients' certificates (CN worker, monitor, operator); a second,
unrelated CA signs an intruder's certificate that also claims CN worker.
The Zenoh helpers of tests/zenoh (free ports, waiting, worker processes) are
reused, not copied.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "zenoh"))

from zenoh_cluster import cluster, free_endpoint  # noqa: F401  (cluster: a fixture)

from altraj.common.session import TransportConfig, open_session
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig, StatusFn
from altraj.orchestrator.evaluator import EvaluationResult

PASSWORDS = {"worker": "w-secret", "monitor": "m-secret", "operator": "o-secret"}
CLIENT_NAMES = ("worker", "monitor", "operator")
STUDY = "s1"


@dataclass(frozen=True)
class Pair:
    """A certificate and its private key (PEM files)."""

    cert: Path
    key: Path


@dataclass(frozen=True)
class Pki:
    """The test PKI: ``ca`` signs ``router`` and ``clients``; ``other_ca`` signs ``intruder``."""

    ca: Path
    other_ca: Path
    router: Pair
    clients: dict[str, Pair]
    intruder: Pair


def _openssl(*args: str | Path) -> None:
    subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True, timeout=30)


def _make_ca(folder: Path, name: str) -> Pair:
    pair = Pair(folder / f"{name}.pem", folder / f"{name}.key")
    _openssl(
        "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-days", "2", "-subj", f"/CN={name}", "-keyout", pair.key, "-out", pair.cert,
    )  # fmt: skip
    return pair


def _make_leaf(folder: Path, name: str, common_name: str, ca: Pair) -> Pair:
    pair = Pair(folder / f"{name}.pem", folder / f"{name}.key")
    csr, ext = folder / f"{name}.csr", folder / f"{name}.ext"
    ext.write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n")
    _openssl(
        "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-subj", f"/CN={common_name}", "-keyout", pair.key, "-out", csr,
    )  # fmt: skip
    _openssl(
        "x509", "-req", "-in", csr, "-CA", ca.cert, "-CAkey", ca.key, "-CAcreateserial",
        "-days", "2", "-extfile", ext, "-out", pair.cert,
    )  # fmt: skip
    return pair


@pytest.fixture(scope="session")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    """A throwaway PKI for the whole test session."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is needed to make test certificates")
    folder = tmp_path_factory.mktemp("pki")
    ca, other = _make_ca(folder, "altraj-test-ca"), _make_ca(folder, "other-ca")
    return Pki(
        ca=ca.cert,
        other_ca=other.cert,
        router=_make_leaf(folder, "router", "router", ca),
        clients={name: _make_leaf(folder, name, name, ca) for name in CLIENT_NAMES},
        intruder=_make_leaf(folder, "intruder", "worker", other),
    )


@pytest.fixture(scope="session")
def dictionary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The router's user:password file."""
    path = tmp_path_factory.mktemp("auth") / "users.txt"
    path.write_text("".join(f"{user}:{pw}\n" for user, pw in PASSWORDS.items()))
    path.chmod(0o600)
    return path


@dataclass
class Served:
    """A router session of the test process serving study s1 with a dispatcher."""

    endpoint: str
    session: zenoh.Session
    dispatcher: Dispatcher
    recorded: list[EvaluationResult]


ServeFn = Callable[..., Served]


@pytest.fixture
def serve() -> Iterator[ServeFn]:
    """``serve(make_transport, jobs=n, status=fn)``: open a router on a fresh loopback port (the
    transport is built by ``make_transport(endpoint)``), serve ``n`` jobs; closed at teardown."""
    opened: list[tuple[zenoh.Session, Dispatcher]] = []

    def start(
        make: Callable[[str], TransportConfig],
        *,
        jobs: int = 0,
        tls: bool = False,
        status: StatusFn | None = None,
    ) -> Served:
        endpoint = free_endpoint()
        if tls:
            endpoint = endpoint.replace("tcp/", "tls/", 1)
        session = open_session(make(endpoint))
        recorded: list[EvaluationResult] = []
        dispatcher = Dispatcher(
            session,
            STUDY,
            record=recorded.extend,
            status=status,
            config=DispatcherConfig(hold_s=0.3),
        )
        for i in range(jobs):
            dispatcher.submit(f"j{i}", [i + 1.0, 0, 0, 0, 0, 0])
        opened.append((session, dispatcher))
        dispatcher.start()
        return Served(endpoint, session, dispatcher, recorded)

    try:
        yield start
    finally:
        for session, dispatcher in reversed(opened):
            dispatcher.close()
            session.close()
