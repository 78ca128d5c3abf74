"""TLS, mutual TLS and user/password on 127.0.0.1: who gets in, who is refused."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh_cluster
from security_support import PASSWORDS, STUDY, Pair, Pki, ServeFn
from zenoh_cluster import ENV, ROOT, Cluster

from altraj.common.keys import StudyKeys
from altraj.common.session import (
    PASSWORD_ENV,
    AuthConfig,
    TlsConfig,
    TransportConfig,
    TransportError,
    client_transport,
    open_session,
    router_transport,
)
from altraj.orchestrator.monitor import query_status

pytestmark = pytest.mark.zenoh
KEYS = StudyKeys(STUDY)
MONITOR = (sys.executable, "-m", "altraj.orchestrator.cli", "monitor", "--study", STUDY)
REFUSAL_WAIT_MS = 1500  # a refused client cannot tell refusal from absence: bound the wait


def _tls_router(pki: Pki, *, mtls: bool = False) -> Callable[[str], TransportConfig]:
    """A factory of TLS router transports with the router's certificate."""
    tls = TlsConfig(
        root_ca=pki.ca, certificate=pki.router.cert, private_key=pki.router.key, mtls=mtls
    )
    return lambda endpoint: router_transport((endpoint,), tls=tls)


def _can_join(endpoint: str, **extra: object) -> bool:
    """Whether a client session opens and can read the status (False: refused)."""
    cfg = client_transport((endpoint,), connect_timeout_ms=REFUSAL_WAIT_MS, **extra)
    try:
        session = open_session(cfg)
    except TransportError:
        return False
    try:
        return query_status(session, KEYS) is not None
    finally:
        session.close()


def _client_tls(ca: Path, pair: Pair | None = None) -> TlsConfig:
    """A client trusting ``ca``; with ``pair``, mutual TLS with that certificate."""
    if pair is None:
        return TlsConfig(root_ca=ca)
    return TlsConfig(root_ca=ca, certificate=pair.cert, private_key=pair.key, mtls=True)


def test_tls_worker_and_monitor_commands(pki: Pki, serve: ServeFn, cluster: Cluster) -> None:
    served = serve(_tls_router(pki), jobs=3, tls=True)
    cluster.endpoint = served.endpoint
    worker = cluster.start_worker("w-tls", "--drain", "--tls-ca", str(pki.ca))
    assert worker.wait(20) == 0, cluster.log("w-tls")
    assert sorted(r.job_id for r in served.recorded) == ["j0", "j1", "j2"]
    monitor = subprocess.run(
        [*MONITOR, "--once", "--json", "--connect", served.endpoint, "--tls-ca", str(pki.ca)],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        timeout=20,
    )
    assert monitor.returncode == 0, monitor.stderr
    assert json.loads(monitor.stdout)["dispatcher"]["done"] == 3


def test_tls_refuses_plain_tcp_and_untrusted_router(pki: Pki, serve: ServeFn) -> None:
    served = serve(_tls_router(pki), tls=True)
    assert _can_join(served.endpoint, tls=_client_tls(pki.ca))
    as_tcp = served.endpoint.replace("tls/", "tcp/", 1)
    assert not _can_join(as_tcp), "plain TCP to a TLS port"
    assert not _can_join(served.endpoint, tls=_client_tls(pki.other_ca))


def test_mutual_tls_refuses_missing_and_foreign_certificates(pki: Pki, serve: ServeFn) -> None:
    served = serve(_tls_router(pki, mtls=True), tls=True)
    assert _can_join(served.endpoint, tls=_client_tls(pki.ca, pki.clients["worker"]))
    assert not _can_join(served.endpoint, tls=_client_tls(pki.ca)), "no cert"
    assert not _can_join(served.endpoint, tls=_client_tls(pki.ca, pki.intruder)), "other CA"


def test_user_password_refuses_wrong_and_missing_credentials(
    dictionary: Path, serve: ServeFn
) -> None:
    auth = AuthConfig(dictionary_file=dictionary)
    served = serve(lambda endpoint: router_transport((endpoint,), auth=auth))
    ok = AuthConfig(user="monitor", password=PASSWORDS["monitor"])
    assert _can_join(served.endpoint, auth=ok)
    assert not _can_join(served.endpoint, auth=AuthConfig(user="monitor", password="guess"))
    assert not _can_join(served.endpoint, auth=AuthConfig(user="nobody", password="x"))
    assert not _can_join(served.endpoint), "no credentials"


def test_worker_command_with_password_over_tls(
    pki: Pki, dictionary: Path, serve: ServeFn, cluster: Cluster, monkeypatch: pytest.MonkeyPatch
) -> None:
    tls = TlsConfig(root_ca=pki.ca, certificate=pki.router.cert, private_key=pki.router.key)
    auth = AuthConfig(dictionary_file=dictionary)

    def make(endpoint: str) -> TransportConfig:
        return router_transport((endpoint,), tls=tls, auth=auth)

    served = serve(make, jobs=2, tls=True)
    cluster.endpoint = served.endpoint
    monkeypatch.setitem(zenoh_cluster.ENV, PASSWORD_ENV, PASSWORDS["worker"])
    args = ("--drain", "--tls-ca", str(pki.ca), "--user", "worker")
    assert cluster.start_worker("w-pw", *args).wait(20) == 0, cluster.log("w-pw")
    assert len(served.recorded) == 2
