"""The shipped deployment files are secure by default (issue 13, item 12), and an
exposed listener without TLS or authentication is warned about."""

from __future__ import annotations

import shlex
from pathlib import Path

from security_support import Pki

from altraj.common.session import (
    AuthConfig,
    TlsConfig,
    TransportConfig,
    exposure_warnings,
    load_acl,
)

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def _env() -> dict[str, str]:
    lines = (DEPLOY / "systemd" / "altraj.env").read_text(encoding="utf-8").splitlines()
    return dict(line.split("=", 1) for line in lines if line and not line.startswith("#"))


def test_systemd_env_uses_tls_auth_and_the_acl() -> None:
    env = _env()
    assert env["ALTRAJ_LISTEN"].startswith("tls/") and env["ALTRAJ_CONNECT"].startswith("tls/")
    orchestrator = shlex.split(env["ALTRAJ_ORCHESTRATOR_ARGS"])
    for option in ("--tls-cert", "--tls-key", "--auth-dictionary", "--acl"):
        assert option in orchestrator, option
    assert {"--tls-ca", "--user"} <= set(shlex.split(env["ALTRAJ_WORKER_ARGS"]))
    acl = load_acl(DEPLOY / "systemd" / "acl.toml")
    assert acl.workers.usernames and acl.monitors.usernames


def test_compose_uses_tls_auth_and_the_acl() -> None:
    text = (DEPLOY / "container" / "compose.yaml").read_text()
    try:
        import yaml

        compose = yaml.safe_load(text)
    except ImportError:  # the same fallback as tests/test_deploy.py
        from test_deploy import read_yaml_subset

        compose = read_yaml_subset(text)
    orchestrator = compose["services"]["orchestrator"]["command"]
    worker = compose["services"]["worker"]["command"]
    assert orchestrator[orchestrator.index("--listen") + 1].startswith("tls/")
    assert {"--auth-dictionary", "--acl", "--tls-cert"} <= set(orchestrator)
    assert worker[worker.index("--connect") + 1].startswith("tls/")
    assert {"--tls-ca", "--user"} <= set(worker)


def test_exposed_listeners_are_warned_about(tmp_path: Path, pki: Pki) -> None:
    """Plain TCP on every interface: no TLS, no authentication. A password file over
    plain TCP, readable by others. Loopback, or TLS with passwords: no warning."""
    open_all = TransportConfig(mode="router", listen=("tcp/0.0.0.0:7447",))
    warnings = exposure_warnings(open_all)
    assert any("without TLS" in w for w in warnings)
    assert any("without authentication" in w for w in warnings)
    users = tmp_path / "users.txt"
    users.write_text("worker:secret\n")
    users.chmod(0o644)
    plain_auth = TransportConfig(
        mode="router", listen=("tcp/0.0.0.0:7447",), auth=AuthConfig(dictionary_file=users)
    )
    warnings = exposure_warnings(plain_auth)
    assert any("plain TCP" in w for w in warnings) and any("chmod 600" in w for w in warnings)
    assert exposure_warnings(TransportConfig(mode="router", listen=("tcp/127.0.0.1:7447",))) == []
    users.chmod(0o600)
    tls = TlsConfig(root_ca=pki.ca, certificate=pki.router.cert, private_key=pki.router.key)
    secure = TransportConfig(
        mode="router",
        listen=("tls/0.0.0.0:7447",),
        tls=tls,
        auth=AuthConfig(dictionary_file=users),
    )
    assert exposure_warnings(secure) == []
