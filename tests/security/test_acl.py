"""Access control on the orchestrator's router: each role can do its job and nothing else.

The router runs in the test process (with the dispatcher of study s1); clients
identify themselves by user/password or by their certificate's common name.
A denied action raises nothing on the sender (ZENOH.md), so every check looks at
the receiving side: the dispatcher's state, the monitor's subscription, the
replies a get collects.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
import zenoh_cluster
from security_support import PASSWORDS, STUDY, Pki, Served, ServeFn
from zenoh_cluster import Cluster, wait_for

from altraj.common.keys import StudyKeys
from altraj.common.messages import (
    Cancel,
    Control,
    ControlReply,
    DispatcherStatus,
    Finished,
    JobRequest,
    LeaseCheck,
    Progress,
    Result,
    Status,
    decode,
    decode_lease_reply,
)
from altraj.common.session import (
    PASSWORD_ENV,
    AclConfig,
    AclRole,
    AuthConfig,
    TlsConfig,
    TransportConfig,
    client_transport,
    open_session,
    router_transport,
)
from altraj.common.vehicle import VEHICLE

pytestmark = pytest.mark.zenoh
KEYS = StudyKeys(STUDY)
ROLES = {"workers": "worker", "monitors": "monitor", "operators": "operator"}
SETTLE_S = 0.3  # time for a declaration or a put to reach the router (and be dropped)


def _acl(kind: str) -> AclConfig:
    """Each role played by the user (or certificate common name) of the same name."""
    field = "usernames" if kind == "password" else "cert_common_names"
    return AclConfig(
        studies=(STUDY,), **{role: AclRole(**{field: (name,)}) for role, name in ROLES.items()}
    )


def _router(kind: str, pki: Pki, dictionary: Path) -> Callable[[str], TransportConfig]:
    if kind == "password":
        auth = AuthConfig(dictionary_file=dictionary)
        return lambda endpoint: router_transport((endpoint,), auth=auth, acl=_acl(kind))
    tls = TlsConfig(
        root_ca=pki.ca, certificate=pki.router.cert, private_key=pki.router.key, mtls=True
    )
    return lambda endpoint: router_transport((endpoint,), tls=tls, acl=_acl(kind))


def _identity(kind: str, name: str, pki: Pki) -> dict[str, object]:
    """The client options of user / certificate ``name``."""
    if kind == "password":
        return {"auth": AuthConfig(user=name, password=PASSWORDS[name])}
    pair = pki.clients[name]
    tls = TlsConfig(root_ca=pki.ca, certificate=pair.cert, private_key=pair.key, mtls=True)
    return {"tls": tls}


@pytest.fixture
def sessions() -> Iterator[list[zenoh.Session]]:
    """Client sessions of the test, closed at teardown."""
    opened: list[zenoh.Session] = []
    try:
        yield opened
    finally:
        for session in opened:
            session.close()


def _client(served: Served, sessions: list[zenoh.Session], **identity: object) -> zenoh.Session:
    session = open_session(client_transport((served.endpoint,), **identity))  # type: ignore[arg-type]
    sessions.append(session)
    return session


def _replies(session: zenoh.Session, key: str, payload: bytes = b"") -> list[bytes]:
    """The ok payloads of a get sent to every matching queryable."""
    replies = session.get(key, payload=payload, target=zenoh.QueryTarget.ALL, timeout=2.0)
    return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]


def _forged_status() -> bytes:
    counters = dict.fromkeys(
        ("queued", "running", "done", "failed", "requeued", "rejected", "duplicates"), 999
    )
    dispatcher = DispatcherStatus(paused=True, workers=[], **counters)
    return Status(study=STUDY, time=0.0, dispatcher=dispatcher).encode()


def _answer_with(payload: bytes, key: str) -> Callable[[zenoh.Query], None]:
    def answer(query: zenoh.Query) -> None:
        query.reply(key, payload)
        query.drop()

    return answer


def _forged_result(job_id: str) -> bytes:
    """A result for an open job under a made-up lease (one of "another epoch")."""
    return Result(
        job_id=job_id,
        lease_id="forged.1",
        worker_id="forger",
        attempt=1,
        z=(1.0, 0, 0, 0, 0, 0),
        y=(6.0, 6.0, 6.0, 6.0),
        wall_s=0.0,
    ).encode()


@pytest.fixture(params=["password", "certificate"])
def kind(request: pytest.FixtureRequest) -> str:
    """How clients identify themselves to the ACL: user name or certificate common name."""
    return str(request.param)


def test_worker_cannot_forge_progress_status_control(
    kind: str, pki: Pki, dictionary: Path, serve: ServeFn, sessions: list[zenoh.Session]
) -> None:
    served = serve(_router(kind, pki, dictionary), tls=kind == "certificate")
    worker = _client(served, sessions, **_identity(kind, "worker", pki))
    forger = _client(served, sessions, **_identity(kind, "worker", pki))  # a 2nd worker session
    monitor = _client(served, sessions, **_identity(kind, "monitor", pki))
    operator = _client(served, sessions, **_identity(kind, "operator", pki))
    seen: list[Progress] = []
    subscriber = monitor.declare_subscriber(
        KEYS.progress, lambda s: seen.append(decode(Progress, s.payload.to_bytes()))
    )
    forged_status = _forged_status()
    forged_control = ControlReply(command="stop", ok=True, paused=True).encode()
    declared = [
        forger.declare_queryable(KEYS.status, _answer_with(forged_status, KEYS.status)),
        forger.declare_queryable(KEYS.control, _answer_with(forged_control, KEYS.control)),
        forger.liveliness().declare_token(StudyKeys("s2").orchestrator),  # would block s2
        subscriber,
    ]
    time.sleep(SETTLE_S)
    forger.put(KEYS.progress, Progress(study=STUDY, seq=0, time=0, event="forged").encode())
    pause = Control(command="pause").encode()
    assert _replies(worker, KEYS.control, pause) == [], "worker sent a control command"
    for reader in (worker, monitor):  # a worker reads the study's vehicle there
        statuses = [decode(Status, p) for p in _replies(reader, KEYS.status)]
        assert [s.dispatcher.done for s in statuses] == [0], "only the orchestrator answers"
    replies = [decode(ControlReply, p) for p in _replies(operator, KEYS.control, pause)]
    assert [(r.command, r.paused) for r in replies] == [("pause", True)], "only the real reply"
    wait_for(lambda: any(p.event == "control" for p in seen), 5, "the real progress event")
    assert not any(p.event == "forged" for p in seen)
    assert not list(served.session.liveliness().get(StudyKeys("s2").orchestrator, timeout=1))
    for entity in declared:
        entity.undeclare()


def test_monitor_cannot_pull_post_or_control(
    kind: str, pki: Pki, dictionary: Path, serve: ServeFn, sessions: list[zenoh.Session]
) -> None:
    served = serve(_router(kind, pki, dictionary), jobs=2, tls=kind == "certificate")
    monitor = _client(served, sessions, **_identity(kind, "monitor", pki))
    pull = JobRequest(worker_id="curious").encode()
    assert _replies(monitor, KEYS.jobs, pull) == [], "monitor pulled a job"
    assert _replies(monitor, KEYS.results, _forged_result("j0")) == [], "monitor posted"
    assert _replies(monitor, KEYS.control, Control(command="pause").encode()) == []
    assert len(_replies(monitor, KEYS.status)) == 1, "the monitor's own right"
    snapshot = served.dispatcher.snapshot()
    assert (snapshot.queued, snapshot.running, snapshot.paused) == (2, 0, False)
    assert served.recorded == [] and list(served.dispatcher.rejections) == []


def test_only_a_worker_checks_leases_and_hears_cancels(
    kind: str, pki: Pki, dictionary: Path, serve: ServeFn, sessions: list[zenoh.Session]
) -> None:
    """The lease check and the orchestrator's cancel put (docs/protocol.md,
    "Cancelled leases") pass the ACL for the worker role only; a worker cannot put
    a cancel to another."""
    served = serve(_router(kind, pki, dictionary), jobs=1, tls=kind == "certificate")
    worker = _client(served, sessions, **_identity(kind, "worker", pki))
    monitor = _client(served, sessions, **_identity(kind, "monitor", pki))
    heard: dict[str, list[bytes]] = {"worker": [], "monitor": []}
    subscribers = [
        session.declare_subscriber(
            KEYS.cancel("w1"), lambda s, who=who: heard[who].append(s.payload.to_bytes())
        )
        for who, session in (("worker", worker), ("monitor", monitor))
    ]
    time.sleep(SETTLE_S)
    check = LeaseCheck(job_id="j0", lease_id="forged.1", worker_id="w1").encode()
    answers = [decode_lease_reply(p) for p in _replies(worker, KEYS.leases, check)]
    assert [type(a) for a in answers] == [Cancel], "no such lease: answered Cancel"
    assert _replies(monitor, KEYS.leases, check) == [], "a monitor checked a lease"
    forger = _client(served, sessions, **_identity(kind, "worker", pki))
    forger.put(KEYS.cancel("w1"), Cancel(job_id="j0", lease_id="l0").encode())
    time.sleep(SETTLE_S)
    assert heard == {"worker": [], "monitor": []}, "a worker put a cancel"
    cancel = Cancel(job_id="j0", lease_id="l1", reason="job j0 already done").encode()
    served.session.put(KEYS.cancel("w1"), cancel)
    wait_for(lambda: heard["worker"] == [cancel], 5, "the worker hears its cancel")
    time.sleep(SETTLE_S)
    assert heard["monitor"] == [], "a monitor heard a cancel"
    for subscriber in subscribers:
        subscriber.undeclare()


def test_only_the_orchestrator_announces_the_end_and_only_workers_hear_it(
    kind: str, pki: Pki, dictionary: Path, serve: ServeFn, sessions: list[zenoh.Session]
) -> None:
    """The study's end travels on its own key (workers do not read progress): the
    worker role may subscribe to it, not put on it; a monitor does not hear it there."""
    served = serve(_router(kind, pki, dictionary), tls=kind == "certificate")
    worker = _client(served, sessions, **_identity(kind, "worker", pki))
    monitor = _client(served, sessions, **_identity(kind, "monitor", pki))
    heard: dict[str, list[Finished]] = {"worker": [], "monitor": []}
    subscribers = [
        session.declare_subscriber(
            KEYS.finished,
            lambda s, who=who: heard[who].append(decode(Finished, s.payload.to_bytes())),
        )
        for who, session in (("worker", worker), ("monitor", monitor))
    ]
    time.sleep(SETTLE_S)
    forger = _client(served, sessions, **_identity(kind, "worker", pki))
    forger.put(KEYS.finished, Finished(study=STUDY, reason="forged").encode())
    time.sleep(SETTLE_S)
    assert heard == {"worker": [], "monitor": []}, "a worker announced the end"
    served.dispatcher.announce_finished("budget")
    wait_for(lambda: len(heard["worker"]) == 1, 5, "the worker hears the end")
    assert heard["worker"][0].reason == "budget"
    time.sleep(SETTLE_S)
    assert heard["monitor"] == [], "a monitor subscribed to the finished key"
    for subscriber in subscribers:
        subscriber.undeclare()


def test_authorised_worker_leaves_when_the_study_finishes(
    kind: str,
    pki: Pki,
    dictionary: Path,
    serve: ServeFn,
    cluster: Cluster,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A worker process (no --drain, no --stay) under the ACL serves the jobs and
    exits 0 on the study's end (the worker role could never read progress, where the
    end used to be announced)."""
    served = serve(_router(kind, pki, dictionary), jobs=2, tls=kind == "certificate")
    cluster.endpoint = served.endpoint
    worker = cluster.start_worker("w-end", *_worker_identity_args(kind, pki, monkeypatch))
    wait_for(lambda: len(served.recorded) == 2, 30, "both jobs recorded")
    served.dispatcher.announce_finished("budget")
    assert worker.wait(20) == 0, cluster.log("w-end")
    assert "finished (budget)" in cluster.log("w-end").splitlines()[-1]


def _worker_identity_args(kind: str, pki: Pki, monkeypatch: pytest.MonkeyPatch) -> tuple[str, ...]:
    """The command-line identity of the worker role (its password in the environment)."""
    if kind == "password":
        monkeypatch.setitem(zenoh_cluster.ENV, PASSWORD_ENV, PASSWORDS["worker"])
        return ("--user", "worker")
    pair = pki.clients["worker"]
    return (
        "--tls-ca",
        str(pki.ca),
        "--tls-cert",
        str(pair.cert),
        "--tls-key",
        str(pair.key),
        "--mtls",
    )


@pytest.mark.parametrize("adapter", ["fake", "representative"])
def test_authorised_worker_process_end_to_end(
    adapter: str,
    kind: str,
    pki: Pki,
    dictionary: Path,
    serve: ServeFn,
    cluster: Cluster,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A worker under the ACL serves every job. The representative adapter first takes
    the study's vehicle from the status (docs/protocol.md, "The study's vehicle"), so
    the worker role must be able to read it, or it waits forever and serves nothing."""
    vehicle = {"vehicle": VEHICLE.configurable()}
    served = serve(
        _router(kind, pki, dictionary), jobs=3, tls=kind == "certificate", status=lambda: vehicle
    )
    cluster.endpoint = served.endpoint
    args = _worker_identity_args(kind, pki, monkeypatch)
    if adapter == "representative":
        args += ("--adapter", "representative")  # the last --adapter wins
    assert cluster.start_worker("w-acl", "--drain", *args).wait(30) == 0, cluster.log("w-acl")
    assert sorted(r.job_id for r in served.recorded) == ["j0", "j1", "j2"]
    assert {r.worker for r in served.recorded} == {"w-acl"}
