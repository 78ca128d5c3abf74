"""The security switches of altraj.common.session: inconsistent settings are refused in one
line before any socket is opened, secrets stay out of messages, the ACL is what we mean."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from security_support import Pki

from altraj.common.session import (
    GRANTS,
    PASSWORD_ENV,
    AclConfig,
    AclRole,
    AuthConfig,
    TlsConfig,
    TransportError,
    add_transport_arguments,
    client_transport,
    load_acl,
    router_transport,
    transport_from_args,
    zenoh_config,
)

TLS_EP, TCP_EP = "tls/127.0.0.1:7447", "tcp/127.0.0.1:7447"


def _router_tls(pki: Pki, **extra: object) -> TlsConfig:
    return TlsConfig(
        root_ca=pki.ca, certificate=pki.router.cert, private_key=pki.router.key, **extra
    )


def _parse(argv: list[str], *, listen: bool) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_transport_arguments(parser, listen=listen)
    return parser.parse_args(argv)


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("tls options on a tcp endpoint", "no endpoint is tls/"),
        ("tls endpoint without options", "tls/ endpoints need TLS options"),
        ("tls client without CA", "needs the CA"),
        ("mtls router with a plain listener", "bypassed by the plain listener"),
        ("mtls router with a plain wildcard listener", "bypassed by the plain listener"),
        ("mtls client without certificate", "--tls-cert and --tls-key"),
        ("client certificate without mtls", "only used with mutual TLS"),
    ],
)
def test_inconsistent_tls_is_refused(pki: Pki, case: str, message: str) -> None:
    client = pki.clients["worker"]
    builds = {
        "tls options on a tcp endpoint": lambda: router_transport((TCP_EP,), tls=_router_tls(pki)),
        "tls endpoint without options": lambda: client_transport((TLS_EP,)),
        "tls client without CA": lambda: client_transport((TLS_EP,), tls=TlsConfig(mtls=False)),
        "mtls router with a plain listener": lambda: router_transport(
            (TLS_EP, "tcp/192.0.2.1:7447"), tls=_router_tls(pki, mtls=True)
        ),
        "mtls router with a plain wildcard listener": lambda: router_transport(
            (TLS_EP, "tcp/[::]:7447"), tls=_router_tls(pki, mtls=True)
        ),
        "mtls client without certificate": lambda: client_transport(
            (TLS_EP,), tls=TlsConfig(root_ca=pki.ca, mtls=True)
        ),
        "client certificate without mtls": lambda: client_transport(
            (TLS_EP,),
            tls=TlsConfig(root_ca=pki.ca, certificate=client.cert, private_key=client.key),
        ),
    }
    with pytest.raises(ValueError, match=message):
        builds[case]()


def test_orchestrator_behind_a_standalone_router(pki: Pki) -> None:
    """deploy/zenohd: a loopback listener for local workers, mTLS to the router; the
    certificate serves both sides. A non-loopback plain listener would bypass mTLS."""
    tls = _router_tls(pki, mtls=True)
    cfg = router_transport(("tcp/127.0.0.1:7448",), connect=(TLS_EP,), tls=tls)
    assert cfg.tls is not None and cfg.connect == (TLS_EP,)
    zenoh_config(cfg)
    with pytest.raises(ValueError, match="bypassed"):
        router_transport(("tcp/0.0.0.0:7448",), connect=(TLS_EP,), tls=tls)


def test_missing_files_and_half_pairs_are_refused(pki: Pki, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such readable file"):
        TlsConfig(root_ca=tmp_path / "absent.pem")
    with pytest.raises(ValueError, match="go together"):
        TlsConfig(certificate=pki.router.cert)
    with pytest.raises(ValueError, match="no such readable file"):
        AuthConfig(dictionary_file=tmp_path / "absent.txt")


def test_user_needs_password_and_password_stays_secret() -> None:
    with pytest.raises(ValueError, match="needs a password"):
        AuthConfig(user="worker")
    with pytest.raises(ValueError, match="without ':'"):
        AuthConfig(user="a:b", password="x")
    auth = AuthConfig(user="worker", password="hunter2")
    cfg = client_transport((TCP_EP,), auth=auth)
    assert "hunter2" not in repr(cfg) and "hunter2" not in str(cfg)


def test_cli_reads_password_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(PASSWORD_ENV, raising=False)
    with pytest.raises(TransportError, match=PASSWORD_ENV):
        transport_from_args(_parse(["--user", "worker"], listen=False), mode="client")
    monkeypatch.setenv(PASSWORD_ENV, "s3cret")
    cfg = transport_from_args(_parse(["--user", "worker"], listen=False), mode="client")
    assert cfg.auth is not None and cfg.auth.password == "s3cret"
    assert not hasattr(_parse([], listen=False), "acl"), "--acl is a router option"


def test_acl_needs_a_router_and_identifiable_subjects(pki: Pki, tmp_path: Path) -> None:
    users = AclConfig(workers=AclRole(usernames=("worker",)))
    certs = AclConfig(workers=AclRole(cert_common_names=("worker",)))
    with pytest.raises(ValueError, match="router only"):
        client_transport((TCP_EP,), acl=users)
    with pytest.raises(ValueError, match="--auth-dictionary"):
        router_transport((TCP_EP,), acl=users)
    with pytest.raises(ValueError, match="--mtls"):
        router_transport((TLS_EP,), tls=_router_tls(pki), acl=certs)
    with pytest.raises(ValueError, match="grants nothing"):
        AclConfig()
    with pytest.raises(ValueError, match="invalid study name"):
        AclConfig(studies=("a/b",), workers=AclRole(usernames=("w",)))
    zenoh_config(router_transport((TLS_EP,), tls=_router_tls(pki, mtls=True), acl=certs))


def test_acl_json_grants_exactly_the_roles(tmp_path: Path) -> None:
    path = tmp_path / "acl.toml"
    path.write_text(
        'studies = ["ascent"]\n[workers]\nusernames = ["w1", "w2"]\n'
        'cert_common_names = ["worker.example"]\n[monitors]\nusernames = ["m"]\n'
    )
    acl = load_acl(path).zenoh_json()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    policies = {p["id"]: p for p in acl["policies"]}
    assert set(policies) == {"workers", "monitors"}  # empty roles grant nothing
    assert policies["workers"]["subjects"] == ["workers-users", "workers-certs"]
    worker_rules = [r for r in acl["rules"] if r["id"] in policies["workers"]["rules"]]
    assert len(worker_rules) == len(GRANTS["workers"])
    granted = {
        (r["flows"][0], m, k) for r in worker_rules for m in r["messages"] for k in r["key_exprs"]
    }
    assert granted == {
        ("ingress", "query", "altraj/ascent/jobs"),
        ("ingress", "query", "altraj/ascent/results"),
        ("egress", "reply", "altraj/ascent/jobs"),
        ("egress", "reply", "altraj/ascent/results"),
        ("ingress", "query", "altraj/ascent/leases"),
        ("egress", "reply", "altraj/ascent/leases"),
        ("ingress", "query", "altraj/ascent/status"),
        ("egress", "reply", "altraj/ascent/status"),
        ("ingress", "declare_subscriber", "altraj/ascent/cancel/*"),
        ("egress", "put", "altraj/ascent/cancel/*"),
        ("ingress", "declare_subscriber", "altraj/ascent/finished"),
        ("egress", "put", "altraj/ascent/finished"),
        ("ingress", "liveliness_token", "altraj/ascent/workers/*"),
    }
    assert all(r["permission"] == "allow" for r in acl["rules"])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("workers = 3", "workers"),
        ("[workers]\nuser = ['w']", "workers.user"),
        ("studies = []", "studies"),
        ("[workers", "cannot read it as TOML"),
    ],
)
def test_bad_acl_file_is_one_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "acl.toml"
    path.write_text(text)
    with pytest.raises(TransportError, match=message) as info:
        load_acl(path)
    assert "\n" not in str(info.value)
    with pytest.raises(TransportError, match="no such file"):
        load_acl(tmp_path / "absent.toml")
