"""Zenoh session configuration for the orchestrator (router), workers and monitors (clients).

:class:`TransportConfig` is the one place where the Zenoh settings of altraj are
chosen (ZENOH.md): multicast scouting and gossip off, clients wait for the
router (``connect/timeout_ms``), a short link lease on workers so that a frozen
worker is noticed within about two seconds, and the security switches
(docs/security.md):

* TLS (``tls/`` endpoints, :class:`TlsConfig`), optionally mutual (client
  certificates signed by the CA the router trusts);
* Zenoh user/password authentication (:class:`AuthConfig`);
* access control on the router (:class:`AclConfig`, default deny): workers may
  only pull jobs, post results, check their leases, read the study's status, hear
  their cancels and the study's end and declare their liveliness token; monitors
  may only read progress and status; operators may also send control commands.

Inconsistent combinations (a TLS option without a ``tls/`` endpoint, a user
without a password, an ACL nobody can be matched against, a missing file) are
refused at construction with one line, not discovered later as a connection
timeout.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from altraj.common.errors import UserError
from altraj.common.keys import PREFIX, check_name
from altraj.common.toml_files import read_toml

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
PASSWORD_ENV = "ALTRAJ_ZENOH_PASSWORD"
ANNOUNCE_WAIT_S = 3.0  # a client says what it waits for once opening takes this long
_SECRET_KEYS = ("transport/auth/usrpwd/password",)


class TransportError(UserError, RuntimeError):
    """The session cannot be configured or opened; the message is one line."""


def _readable(path: Path | None, what: str) -> Path | None:
    """``path`` if it names a readable file (or is None), else a ValueError naming ``what``."""
    if path is not None and not (path.is_file() and os.access(path, os.R_OK)):
        raise ValueError(f"{what} {path}: no such readable file")
    return path


class TlsConfig(BaseModel):
    """TLS material. A router uses ``certificate``/``private_key`` to listen; a client
    uses them to authenticate itself when ``mtls`` is on. ``root_ca`` verifies the peer
    (the router's certificate on a client, the clients' certificates on an mTLS router)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    root_ca: Path | None = None
    certificate: Path | None = None
    private_key: Path | None = None
    mtls: bool = False
    verify_name_on_connect: bool = True

    @model_validator(mode="after")
    def _files(self) -> TlsConfig:
        _readable(self.root_ca, "TLS root CA")
        _readable(self.certificate, "TLS certificate")
        _readable(self.private_key, "TLS private key")
        if (self.certificate is None) != (self.private_key is None):
            raise ValueError("a TLS certificate and its private key go together")
        return self


class AuthConfig(BaseModel):
    """Zenoh user/password authentication: a client sets ``user``/``password``; a
    router sets ``dictionary_file`` (lines ``user:password``). Pair it with TLS."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    user: str | None = None
    password: str | None = Field(default=None, repr=False)
    dictionary_file: Path | None = None

    @model_validator(mode="after")
    def _consistent(self) -> AuthConfig:
        if (self.user is None) != (self.password is None):
            raise ValueError(f"a Zenoh user needs a password (set ${PASSWORD_ENV}) and vice versa")
        if self.user is not None and (not self.user or any(c in self.user for c in ":\n\r")):
            raise ValueError("a Zenoh user name must be non-empty, without ':' or newlines")
        _readable(self.dictionary_file, "user/password dictionary")
        return self


class AclRole(BaseModel):
    """Who plays one role: Zenoh user names (user/password) and/or certificate
    common names (mutual TLS). A client matching either is granted the role."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    usernames: tuple[str, ...] = ()
    cert_common_names: tuple[str, ...] = ()

    @property
    def empty(self) -> bool:
        return not (self.usernames or self.cert_common_names)


Flow = Literal["ingress", "egress"]
# role -> (flow seen from the router, Zenoh message kinds, study key suffixes)
_Grant = tuple[Flow, tuple[str, ...], tuple[str, ...]]
_READ_ONLY: tuple[_Grant, ...] = (
    ("ingress", ("declare_subscriber",), ("progress",)),
    ("egress", ("put",), ("progress",)),
    ("ingress", ("query",), ("status",)),
    ("egress", ("reply",), ("status",)),
)
_ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
GRANTS: dict[str, tuple[_Grant, ...]] = {
    "workers": (
        # status: the study's vehicle and adapter, read before the first job
        # (docs/protocol.md, "The study's vehicle"); a worker may ask, never answer
        ("ingress", ("query",), ("jobs", "results", "leases", "status")),
        ("egress", ("reply",), ("jobs", "results", "leases", "status")),
        ("ingress", ("liveliness_token",), ("workers/*",)),
        ("ingress", ("declare_subscriber",), ("cancel/*", "finished")),
        ("egress", ("put",), ("cancel/*", "finished")),
    ),
    "monitors": _READ_ONLY,
    "operators": (
        *_READ_ONLY,
        ("ingress", ("query",), ("control",)),
        ("egress", ("reply",), ("control",)),
    ),
    # only with a standalone router, where the orchestrator is itself a client
    "orchestrators": (
        ("ingress", _ALL_MESSAGES, ("**",)),
        ("egress", _ALL_MESSAGES, ("**",)),
    ),
}


class AclConfig(BaseModel):
    """Zenoh access control enforced by the router, ``default_permission: deny``.

    ``studies``: the study names covered (``*``: every study). Each role names its
    subjects; a client that matches no role can do nothing. The orchestrator's
    embedded router is not subject to its own ACL (its local session is trusted),
    so ``orchestrators`` is needed only with a standalone router. See
    :data:`GRANTS` for exactly what each role may do.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    studies: tuple[str, ...] = ("*",)
    workers: AclRole = AclRole()
    monitors: AclRole = AclRole()
    operators: AclRole = AclRole()
    orchestrators: AclRole = AclRole()

    @field_validator("studies")
    @classmethod
    def _studies(cls, studies: tuple[str, ...]) -> tuple[str, ...]:
        if not studies:
            raise ValueError("name at least one study, or '*' for every study")
        for study in studies:
            if study != "*":
                check_name("study", study)
        return studies

    @model_validator(mode="after")
    def _grants_something(self) -> AclConfig:
        if all(self.role(name).empty for name in GRANTS):
            raise ValueError("the ACL grants nothing: name workers, monitors or operators")
        return self

    def role(self, name: str) -> AclRole:
        """The subjects of role ``name`` (a key of :data:`GRANTS`)."""
        role: AclRole = getattr(self, name)
        return role

    def needs(self) -> tuple[bool, bool]:
        """Whether some role names users (needs user/password) / certificates (needs mTLS)."""
        roles = [self.role(name) for name in GRANTS]
        return any(r.usernames for r in roles), any(r.cert_common_names for r in roles)

    def zenoh_json(self) -> dict[str, Any]:
        """The ``access_control`` section of the router's Zenoh config."""
        rules: list[dict[str, Any]] = []
        subjects: list[dict[str, Any]] = []
        policies: list[dict[str, Any]] = []
        for name, grants in GRANTS.items():
            role = self.role(name)
            if role.empty:
                continue
            ids = [f"{name}-{i}" for i in range(len(grants))]
            rules += [
                _acl_rule(rule_id, grant, self.studies)
                for rule_id, grant in zip(ids, grants, strict=True)
            ]
            own = _acl_subjects(name, role)
            subjects += own
            policies.append({"id": name, "rules": ids, "subjects": [s["id"] for s in own]})
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }


def _acl_rule(rule_id: str, grant: _Grant, studies: tuple[str, ...]) -> dict[str, Any]:
    flow, messages, suffixes = grant
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": [f"{PREFIX}/{study}/{suffix}" for study in studies for suffix in suffixes],
    }


def _acl_subjects(name: str, role: AclRole) -> list[dict[str, Any]]:
    """One subject per kind of identity (Zenoh ANDs the attributes of one subject)."""
    out: list[dict[str, Any]] = []
    if role.usernames:
        out.append({"id": f"{name}-users", "usernames": list(role.usernames)})
    if role.cert_common_names:
        out.append({"id": f"{name}-certs", "cert_common_names": list(role.cert_common_names)})
    return out


def load_acl(path: Path) -> AclConfig:
    """Read an ACL TOML file (docs/security.md), raising :class:`TransportError` if bad."""
    data = read_toml(path, "--acl", TransportError)
    try:
        return AclConfig.model_validate(data)
    except ValidationError as exc:
        raise TransportError(f"--acl {path}: {_first_error(exc)}") from None


class TransportConfig(BaseModel):
    """How one process joins the Zenoh network."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    mode: Literal["router", "client", "peer"] = "client"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    connect_timeout_ms: int = Field(default=-1, ge=-1)  # -1: wait for the router forever
    lease_ms: int | None = Field(default=None, ge=100)  # transport/link/tx/lease
    multicast_scouting: bool = False
    gossip: bool = False
    tls: TlsConfig | None = None
    auth: AuthConfig | None = None
    acl: AclConfig | None = None

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, endpoints: tuple[str, ...]) -> tuple[str, ...]:
        for endpoint in endpoints:
            protocol, sep, address = endpoint.partition("/")
            if not sep or protocol not in PROTOCOLS or not address:
                raise ValueError(
                    f"endpoint {endpoint!r} must be <protocol>/<address> with protocol "
                    f"among {', '.join(PROTOCOLS)}, e.g. {DEFAULT_ENDPOINT}"
                )
        return endpoints

    @model_validator(mode="after")
    def _security(self) -> TransportConfig:
        _check_tls(self)
        _check_auth(self)
        _check_acl(self)
        return self


def _is_tls(endpoint: str) -> bool:
    return endpoint.startswith("tls/")


def _is_loopback(endpoint: str) -> bool:
    """Whether ``endpoint`` only accepts connections from this machine."""
    address = endpoint.partition("/")[2].split("#")[0]
    host = address.rpartition(":")[0].strip("[]")
    return host in ("127.0.0.1", "localhost", "::1") or endpoint.startswith("unixsock-stream/")


def _check_tls(cfg: TransportConfig) -> None:
    """TLS options need a tls/ endpoint and vice versa; mTLS leaves no plain listener
    reachable from another machine (a loopback one is allowed, e.g. for local workers)."""
    tls, endpoints = cfg.tls, cfg.listen + cfg.connect
    uses_tls = any(_is_tls(e) for e in endpoints)
    if tls is None:
        if uses_tls:
            raise ValueError("tls/ endpoints need TLS options (--tls-ca, --tls-cert, --tls-key)")
        return
    if not uses_tls:
        raise ValueError("TLS options given but no endpoint is tls/ (e.g. tls/127.0.0.1:7447)")
    if cfg.listen and tls.certificate is None:
        raise ValueError("a TLS listener needs its certificate and key (--tls-cert, --tls-key)")
    if cfg.connect and not cfg.listen and tls.root_ca is None:
        raise ValueError("a TLS client needs the CA of the router's certificate (--tls-ca)")
    if not tls.mtls:
        if not cfg.listen and tls.certificate is not None:
            raise ValueError("a client certificate is only used with mutual TLS (--mtls)")
        return
    if cfg.listen and tls.root_ca is None:
        raise ValueError("a mutual-TLS listener needs the CA of the clients' certificates")
    if not cfg.listen and tls.certificate is None:
        raise ValueError("mutual TLS needs this client's --tls-cert and --tls-key")
    plain = [e for e in cfg.listen if not _is_tls(e) and not _is_loopback(e)]
    if plain:
        raise ValueError(f"mutual TLS would be bypassed by the plain listener(s) {plain}")


def _check_auth(cfg: TransportConfig) -> None:
    if cfg.auth is not None and cfg.auth.dictionary_file is not None and not cfg.listen:
        raise ValueError("a user/password dictionary is for a listening router (--listen)")


def _check_acl(cfg: TransportConfig) -> None:
    """An ACL is a router's, and its subjects must be identifiable."""
    if cfg.acl is None:
        return
    if cfg.mode != "router":
        raise ValueError("access control (--acl) is enforced by the router only")
    users, certs = cfg.acl.needs()
    if users and (cfg.auth is None or cfg.auth.dictionary_file is None):
        raise ValueError("the ACL names users: the router needs --auth-dictionary")
    if certs and (cfg.tls is None or not cfg.tls.mtls):
        raise ValueError("the ACL names certificate common names: the router needs --mtls")


def exposure_warnings(cfg: TransportConfig) -> list[str]:
    """What is unsafe in a listening configuration (docs/security.md), one line each:
    a non-loopback listener without TLS or without authentication, user/password
    without TLS, a password dictionary other users can read."""
    out: list[str] = []
    exposed = [e for e in cfg.listen if not _is_loopback(e)]
    tls = cfg.tls is not None and any(_is_tls(e) for e in cfg.listen)
    dictionary = None if cfg.auth is None else cfg.auth.dictionary_file
    authenticated = dictionary is not None or (cfg.tls is not None and cfg.tls.mtls)
    where = ", ".join(exposed)
    if exposed and not tls:
        out.append(f"listening on {where} without TLS: traffic (and passwords) in clear")
    if exposed and not authenticated:
        out.append(f"listening on {where} without authentication: anyone can take jobs")
    if dictionary is not None and not tls:
        out.append("--auth-dictionary over plain TCP: passwords cross the network in clear")
    if dictionary is not None and dictionary.stat().st_mode & 0o077:
        out.append(f"{dictionary} is readable by other users (chmod 600 it)")
    return out


def warn_if_exposed(cfg: TransportConfig) -> None:
    """Print :func:`exposure_warnings` on stderr, each naming docs/security.md."""
    for warning in exposure_warnings(cfg):
        print(f"altraj: warning: {warning} (see docs/security.md)", file=sys.stderr, flush=True)


def router_transport(
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,), **extra: Any
) -> TransportConfig:
    """The orchestrator's embedded router listening on ``listen``."""
    return TransportConfig(mode="router", listen=listen, **extra)


def client_transport(
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,), **extra: Any
) -> TransportConfig:
    """A worker or monitor connecting to the router at ``connect``."""
    return TransportConfig(mode="client", connect=connect, **extra)


def zenoh_config(cfg: TransportConfig) -> zenoh.Config:
    """Translate a :class:`TransportConfig` into a ``zenoh.Config``."""
    entries: dict[str, Any] = {
        "mode": cfg.mode,
        "scouting/multicast/enabled": cfg.multicast_scouting,
        "scouting/gossip/enabled": cfg.gossip,
        "connect/timeout_ms": cfg.connect_timeout_ms,
    }
    if cfg.listen:
        entries["listen/endpoints"] = list(cfg.listen)
    elif cfg.mode == "peer":
        entries["listen/endpoints"] = []  # a peer listens on every interface by default
    if cfg.connect:
        entries["connect/endpoints"] = list(cfg.connect)
    if cfg.lease_ms is not None:
        entries["transport/link/tx/lease"] = cfg.lease_ms
    if cfg.tls is not None:
        entries.update(
            _tls_entries(cfg.tls, listening=bool(cfg.listen), connecting=bool(cfg.connect))
        )
    if cfg.auth is not None:
        entries.update(_auth_entries(cfg.auth))
    if cfg.acl is not None:
        entries["access_control"] = cfg.acl.zenoh_json()
    config = zenoh.Config()
    for key, value in entries.items():
        try:
            config.insert_json5(key, json.dumps(value))
        except Exception as exc:  # zenoh raises a bare ZError with a Rust location
            shown = "<hidden>" if key in _SECRET_KEYS else repr(value)
            raise TransportError(f"bad Zenoh setting {key}={shown}: {_short(exc)}") from None
    return config


def _tls_entries(tls: TlsConfig, *, listening: bool, connecting: bool) -> dict[str, Any]:
    """The TLS keys; the own certificate serves the listener and, when this process also
    connects (an orchestrator behind a standalone router), its mTLS client side."""
    prefix = "transport/link/tls/"
    out: dict[str, Any] = {
        prefix + "enable_mtls": tls.mtls,
        prefix + "verify_name_on_connect": tls.verify_name_on_connect,
    }
    if tls.root_ca is not None:
        out[prefix + "root_ca_certificate"] = str(tls.root_ca)
    roles = [r for r, used in (("listen", listening), ("connect", connecting)) if used]
    for role in roles:
        if tls.certificate is not None and tls.private_key is not None:
            out[f"{prefix}{role}_certificate"] = str(tls.certificate)
            out[f"{prefix}{role}_private_key"] = str(tls.private_key)
    return out


def _auth_entries(auth: AuthConfig) -> dict[str, Any]:
    prefix = "transport/auth/usrpwd/"
    out: dict[str, Any] = {}
    if auth.user is not None:
        out[prefix + "user"] = auth.user
    if auth.password is not None:
        out[prefix + "password"] = auth.password
    if auth.dictionary_file is not None:
        out[prefix + "dictionary_file"] = str(auth.dictionary_file)
    return out


def undeclare(entity: Any, attempts: int = 200, wait_s: float = 0.005) -> None:
    """``entity.undeclare()`` (a subscriber, queryable or liveliness token), retried
    while zenoh-python refuses with ``RuntimeError: Already borrowed``: another thread
    (a callback still running on that object) holds it for a moment, PyO3's runtime
    borrow check. Seen in CI when a dispatcher closed while it answered a query; a
    held borrow lasts microseconds, so ``attempts`` x ``wait_s`` (1 s) is ample; after
    that the error is raised."""
    for _ in range(attempts - 1):
        try:
            entity.undeclare()
            return
        except RuntimeError as exc:
            if "borrowed" not in str(exc):
                raise
            time.sleep(wait_s)
    entity.undeclare()


def open_session(cfg: TransportConfig) -> zenoh.Session:
    """Open a Zenoh session, raising :class:`TransportError` with one line on failure.

    A client refused by the router (bad certificate, wrong password) cannot tell
    that from an absent router: with ``connect_timeout_ms=-1`` it waits, with a
    bound it fails with "Unable to connect" (the router logs the reason).
    """
    config = zenoh_config(cfg)
    try:
        return zenoh.open(config)
    except Exception as exc:
        where = ", ".join(cfg.listen or cfg.connect) or "default endpoints"
        raise TransportError(
            f"cannot open Zenoh {cfg.mode} session on {where}: {_short(exc)}"
        ) from None


def open_until(
    cfg: TransportConfig,
    stop: threading.Event,
    timeout_s: float | None,
    what: str = "the Zenoh router",
) -> zenoh.Session | None:
    """Open a client session, waiting up to ``timeout_s`` (None: forever) for the router,
    unless ``stop`` is set first (a signal handler sets it): then None.

    ``zenoh.open`` blocks in native code where Python runs no signal handler, so it runs
    on a helper thread while this one waits, saying on stderr what it waits for. A router
    that refuses this client (certificate, password) cannot be told from an absent one:
    both end in the same one-line :class:`TransportError` when the time is up.
    """
    where = ", ".join(cfg.connect) or "default endpoints"
    timeout_ms = -1 if timeout_s is None else max(1, round(timeout_s * 1000))
    cfg = cfg.model_copy(update={"connect_timeout_ms": timeout_ms})
    box: dict[str, Any] = {}

    def opener() -> None:
        try:
            box["session"] = open_session(cfg)
        except BaseException as exc:  # re-raised on the calling thread
            box["error"] = exc

    thread = threading.Thread(target=opener, name="altraj-open", daemon=True)
    thread.start()
    thread.join(timeout=ANNOUNCE_WAIT_S)
    if thread.is_alive() and not stop.is_set():
        limit = "" if timeout_s is None else f" (up to {timeout_s:g} s, --connect-timeout)"
        print(f"altraj: waiting for {what} at {where}{limit}", file=sys.stderr, flush=True)
    while thread.is_alive() and not stop.is_set():
        thread.join(timeout=0.1)
    error = box.get("error")
    if error is not None:
        if "Unable to connect" not in str(error):
            raise error
        within = "" if timeout_s is None else f" within {timeout_s:g} s"
        raise TransportError(
            f"no router answered at {where}{within}: is it up? (a router that refuses "
            "this client's certificate or password looks the same: see the router's log)"
        ) from None
    session: zenoh.Session | None = box.get("session")
    if session is not None and stop.is_set():
        session.close()  # opened just as the stop came: nothing was declared yet
        return None
    return session


class StopOnSignals:
    """SIGTERM / SIGINT set :attr:`stop` (main thread only); :meth:`restore` undoes it."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self._previous: dict[int, Any] = {}

    def install(self) -> StopOnSignals:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGTERM, signal.SIGINT):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def _handle(self, _signum: int, _frame: FrameType | None) -> None:
        self.stop.set()

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()


def _short(exc: BaseException) -> str:
    """The first line of a Zenoh error, without the Rust source location."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text.split(" at /")[0]


def _first_error(exc: ValidationError) -> str:
    """``field.path: message`` of the first pydantic error, in one line."""
    first = exc.errors(include_url=False)[0]
    where = ".".join(map(str, first["loc"]))
    message = str(first["msg"]).removeprefix("Value error, ")
    return f"{where}: {message}" if where else message


def add_transport_arguments(parser: argparse.ArgumentParser, *, listen: bool = False) -> None:
    """Add --connect (or --listen), TLS, user/password and (router) --acl options."""
    group = parser.add_argument_group("transport")
    if listen:
        group.add_argument(
            "--listen",
            action="append",
            metavar="ENDPOINT",
            help=f"Zenoh endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})",
        )
    group.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh router endpoint to connect to (repeatable"
        + ("" if listen else f"; default {DEFAULT_ENDPOINT}")
        + ")",
    )
    if not listen:
        group.add_argument(
            "--connect-timeout",
            type=float,
            metavar="S",
            help="give up when no router answers within S seconds (0: wait forever)",
        )
    group.add_argument("--tls-ca", type=Path, metavar="PEM", help="root CA certificate")
    group.add_argument("--tls-cert", type=Path, metavar="PEM", help="own certificate")
    group.add_argument("--tls-key", type=Path, metavar="PEM", help="own private key")
    group.add_argument("--mtls", action="store_true", help="mutual TLS")
    group.add_argument("--user", help=f"Zenoh user (password from ${PASSWORD_ENV})")
    if listen:
        group.add_argument(
            "--auth-dictionary",
            type=Path,
            metavar="FILE",
            help="file of user:password lines the router accepts",
        )
        group.add_argument(
            "--acl",
            type=Path,
            metavar="FILE.toml",
            help="access control: which users / certificate names are workers, monitors, "
            "operators (docs/security.md); everything else is denied",
        )


def connect_timeout_from_args(args: argparse.Namespace, default: float | None) -> float | None:
    """``--connect-timeout`` in seconds (None: wait forever), ``default`` if not given."""
    value = getattr(args, "connect_timeout", None)
    if value is None:
        return default
    if not value >= 0:
        raise TransportError(f"--connect-timeout must be >= 0 seconds, got {value}")
    return None if value == 0 else float(value)


def transport_from_args(
    args: argparse.Namespace,
    *,
    mode: Literal["router", "client", "peer"],
    lease_ms: int | None = None,
) -> TransportConfig:
    """Build a :class:`TransportConfig` from the options of :func:`add_transport_arguments`."""
    listen = tuple(getattr(args, "listen", None) or ())
    connect = tuple(args.connect or ())
    if mode == "router" and not listen:
        listen = (DEFAULT_ENDPOINT,)
    if mode != "router" and not connect:
        connect = (DEFAULT_ENDPOINT,)
    dictionary = getattr(args, "auth_dictionary", None)
    acl_path = getattr(args, "acl", None)
    try:
        tls = None
        if args.tls_ca or args.tls_cert or args.tls_key or args.mtls:
            tls = TlsConfig(
                root_ca=args.tls_ca,
                certificate=args.tls_cert,
                private_key=args.tls_key,
                mtls=args.mtls,
            )
        auth = None
        if args.user or dictionary:
            password = os.environ.get(PASSWORD_ENV) if args.user else None
            auth = AuthConfig(user=args.user, password=password, dictionary_file=dictionary)
        return TransportConfig(
            mode=mode,
            listen=listen,
            connect=connect,
            lease_ms=lease_ms,
            tls=tls,
            auth=auth,
            acl=None if acl_path is None else load_acl(acl_path),
        )
    except ValidationError as exc:
        raise TransportError(_first_error(exc)) from None
