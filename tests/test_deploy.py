"""deploy/: the files that cannot run here (no systemd as PID 1, no container
engine, no zenohd binary) are parsed and checked; the scripts that can run, do.

Every ``altraj ...`` command line found in deploy/ and docs/cluster.md is parsed
by the real ``altraj`` argument parser (after the placeholders are substituted),
so a renamed sub-command or flag breaks this test, not a user's cluster.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import socket
import stat
import subprocess
import time
from pathlib import Path

import pytest

from altraj.orchestrator.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
SBATCH = DEPLOY / "slurm" / "altraj.sbatch"
HETJOB = DEPLOY / "slurm" / "altraj-hetjob.sbatch"
SYSTEMD = DEPLOY / "systemd"
SERVE = DEPLOY / "bin" / "altraj-serve"
PARSER = build_parser()
# altraj at the start of a command: line start, after an operator or a quote,
# or after nohup/exec/timeout
ALTRAJ_COMMAND = re.compile(
    r"(?:^|[;&|'(]\s*|\b(?:nohup|exec)\s+)\s*(?P<cmd>(?:\S*/)?altraj(?:-serve)?\s)"
)


def parse_altraj(argv: list[str], where: str) -> object:
    """Parse ``altraj ARGS`` (or ``altraj-serve ARGS`` = ``altraj orchestrator ARGS``)."""
    name = Path(argv[0]).name
    assert name in {"altraj", "altraj-serve"}, f"{where}: not an altraj command: {argv}"
    args = (["orchestrator"] if name == "altraj-serve" else []) + argv[1:]
    args = [a for a in args if a not in {"-h", "--help"}]
    if len(args) <= 1:  # `altraj --help`, or naming a sub-command: `altraj monitor`
        assert not args or args[0] in COMMANDS, f"{where}: no sub-command {args[0]!r}"
        return None
    try:
        return PARSER.parse_args(args)
    except SystemExit as exc:
        pytest.fail(f"{where}: `{shlex.join(argv)}` is not a valid altraj command line ({exc})")


def commands_in_text(text: str) -> list[str]:
    """``altraj ...`` command lines in prose, code blocks and comments: comment
    markers dropped, backslash continuations joined, each cut at a shell
    operator or quote."""
    lines = []
    for raw in text.splitlines():
        line = re.sub(r"^\s*(#|//)\s?", "", raw)
        if lines and lines[-1].endswith("\\"):
            lines[-1] = lines[-1][:-1] + " " + line.strip()
        else:
            lines.append(line)
    found = []
    for line in lines:
        for m in ALTRAJ_COMMAND.finditer(line):
            rest = line[m.start("cmd") :]
            cut = re.search(r"\s(?:>|2>|&&|\||;|&|#)|[`'(]|\)$", rest)
            found.append(rest[: cut.start()] if cut else rest)
    return found


# ---- documentation and comments ------------------------------------------------


DOCUMENTED = [
    ROOT / "docs" / "cluster.md",
    DEPLOY / "README.md",
    DEPLOY / "tls" / "README.md",
    DEPLOY / "zenohd" / "router.json5",
]


@pytest.mark.parametrize("path", DOCUMENTED, ids=lambda p: str(p.relative_to(ROOT)))
def test_documented_commands_are_real(path: Path) -> None:
    text = path.read_text()
    if path.suffix == ".md":  # code only: fenced blocks and `inline code`
        fenced = re.findall(r"^```[a-z]*\n(.*?)^```", text, re.M | re.S)
        text = "\n".join(
            fenced + re.findall(r"`([^`\n]+)`", re.sub(r"^```.*?^```", "", text, flags=re.M | re.S))
        )
    commands = commands_in_text(text)
    if path.suffix == ".md":
        assert commands, f"{path}: no altraj command found"
    for command in commands:
        parse_altraj(shlex.split(command), str(path.relative_to(ROOT)))


def test_docs_cover_the_brief() -> None:
    text = (ROOT / "docs" / "cluster.md").read_text()
    for needle in (
        "altraj.sbatch",
        "altraj-hetjob.sbatch",
        "--resume",
        "altraj monitor",
        "zenohd",
        "deploy/tls",
        "--connect tcp/",
        "--processes",
        "SLURM_SUBMIT_DIR",
    ):
        assert needle in text, needle
    for link in re.findall(r"\]\(([^)#]+)\)", text):
        assert (ROOT / "docs" / link).resolve().exists(), link


def test_every_deploy_file_is_described() -> None:
    readme = (DEPLOY / "README.md").read_text()
    for path in DEPLOY.rglob("*"):
        if path.is_file() and path.name != "README.md":
            rel = str(path.relative_to(DEPLOY))
            assert f"`{rel}`" in readme or f"`{Path(rel).name}`" in readme, rel


# ---- Slurm scripts: bash syntax, and a dry run with stand-ins for Slurm --------


def _dry_run(script: Path, tmp_path: Path, env: dict[str, str]) -> list[str]:
    stubs = tmp_path / "bin"
    stubs.mkdir(exist_ok=True)
    scontrol = stubs / "scontrol"  # `scontrol show hostnames LIST`, for plain lists
    scontrol.write_text('#!/bin/sh\necho "$4" | tr , "\\n"\n')
    scontrol.chmod(0o755)
    full = {
        "PATH": f"{stubs}:{os.environ['PATH']}",
        "SLURM_JOB_ID": "123456",
        "SLURM_SUBMIT_DIR": str(tmp_path),
        "ALTRAJ_DRY_RUN": "1",
        "ALTRAJ_HOST": "10.1.0.1",
        **env,
    }
    out = subprocess.run(
        ["bash", str(script)], env=full, capture_output=True, text=True, timeout=10, check=False
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


@pytest.mark.parametrize("script", [SBATCH, HETJOB], ids=lambda p: p.name)
def test_sbatch_scripts_are_valid_bash(script: Path) -> None:
    assert os.access(script, os.X_OK)
    assert script.read_text().startswith("#!/bin/bash\n")
    subprocess.run(["bash", "-n", str(script)], check=True, timeout=10)
    directives = [ln for ln in script.read_text().splitlines() if ln.startswith("#SBATCH")]
    assert any("--signal=B:USR1@" in d for d in directives)


def test_sbatch_dry_run(tmp_path: Path) -> None:
    # 3 nodes x 32 CPUs, 8-core CFD jobs: 4 workers per node, 12 in all
    lines = _dry_run(
        SBATCH,
        tmp_path,
        {
            "SLURM_JOB_NODELIST": "n01,n02,n03",
            "SLURM_JOB_NUM_NODES": "3",
            "SLURM_CPUS_ON_NODE": "32",
            "SLURM_CPUS_PER_TASK": "8",
            "ALTRAJ_STUDY": "s1",
            "ALTRAJ_CONFIG": "ascent.toml",
            "ALTRAJ_COST": "2",
            "ALTRAJ_WORKER_ARGS": "--tls-ca ca.pem --mtls",
            "ALTRAJ_PROTOCOL": "tls",
        },
    )
    assert lines[0] == "workers=12 workers_per_node=4 cores_per_job=8"
    orch = parse_altraj(shlex.split(lines[1]), "orchestrator")
    worker = parse_altraj(shlex.split(lines[2]), "worker")
    port = 20000 + 123456 % 20000
    assert orch.command == "orchestrator" and orch.study == "s1" and not orch.resume
    assert orch.listen == [f"tls/10.1.0.1:{port}"] and orch.config == "ascent.toml"
    assert orch.out == str(tmp_path / "s1.h5")  # the store goes to $SLURM_SUBMIT_DIR
    assert worker.command == "worker" and worker.connect == [f"tls/10.1.0.1:{port}"]
    assert worker.cost == 2.0 and worker.mtls and worker.adapter == "representative"
    # a second submission finds the store and resumes
    (tmp_path / "s1.h5").write_bytes(b"")
    lines = _dry_run(
        SBATCH,
        tmp_path,
        {
            "SLURM_JOB_NODELIST": "n01",
            "ALTRAJ_STUDY": "s1",
            "ALTRAJ_CORES_PER_JOB": "1",
            "SLURM_CPUS_ON_NODE": "2",
        },
    )
    assert lines[0] == "workers=2 workers_per_node=2 cores_per_job=1"
    assert parse_altraj(shlex.split(lines[1]), "orchestrator").resume


def test_hetjob_dry_run(tmp_path: Path) -> None:
    lines = _dry_run(
        HETJOB,
        tmp_path,
        {
            "SLURM_JOB_NODELIST_HET_GROUP_0": "login1",
            "SLURM_JOB_NODELIST_HET_GROUP_1": "n01,n02",
            "SLURM_JOB_NUM_NODES_HET_GROUP_1": "2",
            "SLURM_JOB_CPUS_PER_NODE_HET_GROUP_1": "32(x2)",
            "SLURM_CPUS_PER_TASK_HET_GROUP_1": "4",
            "ALTRAJ_PORT": "7447",
        },
    )
    assert lines[0] == "workers=16 workers_per_node=8 cores_per_job=4"
    orch = parse_altraj(shlex.split(lines[1]), "orchestrator")
    worker = parse_altraj(shlex.split(lines[2]), "worker")
    assert orch.listen == ["tcp/10.1.0.1:7447"] and worker.connect == ["tcp/10.1.0.1:7447"]
    text = HETJOB.read_text()
    assert "#SBATCH hetjob" in text and "--het-group=0" in text and "--het-group=1" in text


# ---- altraj-serve ------------------------------------------------------------------


def test_altraj_serve_resumes_when_the_store_exists(tmp_path: Path) -> None:
    stub = tmp_path / "altraj"
    stub.write_text('#!/bin/sh\nprintf "%s\\n" "$@"\n')
    stub.chmod(0o755)
    env = {**os.environ, "ALTRAJ": str(stub)}

    def serve(*args: str) -> list[str]:
        out = subprocess.run(
            [str(SERVE), *args],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return out.stdout.splitlines()

    assert serve("--study", "a") == ["orchestrator", "--study", "a"]
    (tmp_path / "a.h5").write_bytes(b"")
    assert serve("--study", "a") == ["orchestrator", "--study", "a", "--resume"]
    assert serve("--study=a", "--resume") == ["orchestrator", "--study=a", "--resume"]
    assert serve("--study", "a", "--out", "b.h5") == [
        "orchestrator",
        "--study",
        "a",
        "--out",
        "b.h5",
    ]
    (tmp_path / "b.h5").write_bytes(b"")
    assert serve("--study", "x", "--out=b.h5")[-1] == "--resume"


# ---- systemd -------------------------------------------------------------------------


def read_unit(path: Path) -> dict[str, list[tuple[str, str]]]:
    """A systemd unit as {section: [(key, value), ...]} (keys may repeat)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith(("#", ";")):
            continue
        if m := re.fullmatch(r"\[(\w+)\]", line.strip()):
            current = sections.setdefault(m.group(1), [])
            continue
        key, sep, value = line.partition("=")
        assert sep and current is not None and re.fullmatch(r"[A-Za-z]+", key), (
            f"{path.name}:{n}: not a KEY=VALUE line in a section: {line!r}"
        )
        assert not value.endswith("\\"), f"{path.name}:{n}: keep commands on one line"
        current.append((key, value))
    return sections


def read_env_file(path: Path) -> dict[str, str]:
    env = {}
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, sep, value = line.partition("=")
            assert sep and re.fullmatch(r"[A-Z_][A-Z0-9_]*", key), line
            env[key] = value
    return env


def expand_exec(value: str, env: dict[str, str]) -> list[str]:
    """systemd's ExecStart expansion: ${VAR} in a word, $VAR split on blanks, %i, %H."""
    value = value.replace("%i", "3").replace("%H", "node07")
    for name in re.findall(r"\$\{(\w+)\}", value):
        assert name in env, f"${{{name}}} is not in the example env file"
    value = re.sub(r"\$\{(\w+)\}", lambda m: env[m.group(1)], value)
    argv = []
    for word in shlex.split(value):
        if m := re.fullmatch(r"\$(\w+)", word):
            assert m.group(1) in env, f"${m.group(1)} is not in the example env file"
            argv += env[m.group(1)].split()
        else:
            argv.append(word)
    return argv


ENV = read_env_file(SYSTEMD / "altraj.env")


@pytest.mark.parametrize("unit", ["altraj-orchestrator.service", "altraj-worker@.service"])
def test_systemd_units(unit: str) -> None:
    sections = read_unit(SYSTEMD / unit)
    assert set(sections) == {"Unit", "Service", "Install"}
    service = sections["Service"]
    values = dict(service)
    assert ("EnvironmentFile", "/etc/altraj/altraj.env") in service
    assert values["KillSignal"] == "SIGTERM"
    assert values["KillMode"] == "mixed"  # SIGTERM to altraj only, not to the CFD solver
    assert values["Restart"] == "on-failure"
    hours = re.fullmatch(r"(\d+)h", values["TimeoutStopSec"])
    assert hours and int(hours.group(1)) >= 1, "TimeoutStopSec must outlast a CFD job"
    assert values["User"] != "root"
    assert dict(sections["Install"])["WantedBy"] == "multi-user.target"
    argv = expand_exec(values["ExecStart"], ENV)
    assert Path(argv[0]).is_absolute()
    args = parse_altraj(argv, unit)
    if unit.startswith("altraj-worker"):
        assert args.command == "worker" and args.worker_id == "node07-3"
        assert args.connect == [ENV["ALTRAJ_CONNECT"]] and args.study == ENV["ALTRAJ_STUDY"]
    else:
        assert args.command == "orchestrator" and args.listen == [ENV["ALTRAJ_LISTEN"]]
        assert args.out.startswith(values["WorkingDirectory"])


def test_systemd_env_file_with_tls_examples() -> None:
    # the commented TLS examples must also be valid options
    text = (SYSTEMD / "altraj.env").read_text()
    for key in ("ALTRAJ_ORCHESTRATOR_ARGS", "ALTRAJ_WORKER_ARGS"):
        example = re.search(rf"^#\s+{key}=(.*)$", text, re.M)
        assert example, key
        env = {**ENV, key: example.group(1)}
        unit = "altraj-orchestrator.service" if "ORCH" in key else "altraj-worker@.service"
        argv = expand_exec(dict(read_unit(SYSTEMD / unit)["Service"])["ExecStart"], env)
        assert parse_altraj(argv, f"{unit} with {key}").mtls


# ---- container -------------------------------------------------------------------------


def test_containerfile() -> None:
    lines = [
        ln
        for ln in (DEPLOY / "container" / "Containerfile").read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    instructions = [ln.split()[0] for ln in lines if not ln.startswith(" ")]
    assert lines[0] == "FROM python:3.11-slim"
    for ln in lines:
        if ln.startswith("COPY"):
            for src in ln.split()[1:-1]:
                assert (ROOT / src).exists(), f"COPY source {src} missing (context = repo root)"
    users = [ln.split()[1] for ln in lines if ln.startswith("USER")]
    assert users and users[-1] not in {"root", "0"}
    assert 'ENTRYPOINT ["altraj"]' in lines
    assert instructions.index("USER") < instructions.index("ENTRYPOINT")
    assert "pip install ." in "\n".join(lines)
    # the usage comments: `podman run [options] altraj ARGS` runs ENTRYPOINT altraj ARGS
    text = (DEPLOY / "container" / "Containerfile").read_text()
    runs = re.findall(r"podman run (.*)", re.sub(r"\\\n#\s*", " ", text))
    assert runs
    for run in runs:
        argv = shlex.split(run)
        image = argv.index("altraj")
        parse_altraj(["altraj", *argv[image + 1 :]], f"Containerfile: podman run {run}")


def read_yaml_subset(text: str) -> dict:
    """Enough YAML for compose.yaml (no PyYAML dependency): block mappings, block
    lists of scalars, flow lists [a, b], quoted scalars, comments."""

    def scalar(s: str) -> object:
        s = s.strip()
        if s.startswith("[") and s.endswith("]"):
            return [scalar(x) for x in s[1:-1].split(",") if x.strip()]
        if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":
            return s[1:-1]
        return s

    root: dict = {}
    stack: list[tuple[int, object]] = [(-1, root)]
    pending: tuple[int, dict, str] | None = None  # a "key:" whose value is below it
    for raw in text.splitlines():
        line = re.sub(r"\s+#.*$", "", raw) if not raw.lstrip().startswith("#") else ""
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        body = line.strip()
        if pending is not None:
            p_indent, parent, key = pending
            assert indent > p_indent, f"empty value for {key!r}"
            parent[key] = [] if body.startswith("- ") else {}
            stack.append((p_indent, parent[key]))
            pending = None
        while stack[-1][0] >= indent and len(stack) > 1:
            stack.pop()
        container = stack[-1][1]
        if body.startswith("- "):
            assert isinstance(container, list), f"list item outside a list: {raw!r}"
            container.append(scalar(body[2:]))
            continue
        key, sep, value = body.partition(":")
        assert sep and isinstance(container, dict), f"cannot read {raw!r}"
        if value.strip():
            container[key.strip()] = scalar(value)
        else:
            container[key.strip()] = None
            pending = (indent, container, key.strip())
    return root


def _compose_vars(word: str) -> str:
    return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: m.group(2), word)


def test_compose() -> None:
    path = DEPLOY / "container" / "compose.yaml"
    try:
        import yaml

        compose = yaml.safe_load(path.read_text())
    except ImportError:
        compose = read_yaml_subset(path.read_text())
    services = compose["services"]
    assert set(services) == {"orchestrator", "worker", "zenohd"}
    assert services["zenohd"]["profiles"] == ["router"]
    assert "profiles" not in services["orchestrator"] and "profiles" not in services["worker"]
    build = services["orchestrator"]["build"]
    assert (path.parent / build["context"] / build["dockerfile"]).resolve().exists()
    orch = [_compose_vars(w) for w in services["orchestrator"]["command"]]
    args = parse_altraj([services["orchestrator"]["entrypoint"][0], *orch], "compose orchestrator")
    assert args.listen == ["tls/0.0.0.0:7447"] and args.out.startswith("/data/")
    worker = [_compose_vars(w) for w in services["worker"]["command"]]
    args = parse_altraj(["altraj", *worker], "compose worker")  # ENTRYPOINT ["altraj"]
    assert args.connect == ["tls/orchestrator:7447"]
    for name in ("orchestrator", "worker"):
        assert services[name]["stop_signal"] == "SIGTERM"
    for volume in services["zenohd"]["volumes"]:
        src = volume.split(":")[0]
        if src.endswith(".json5"):
            assert (path.parent / src).resolve().exists(), src
    assert "altraj-data" in compose["volumes"]


def test_yaml_subset_reader() -> None:
    doc = read_yaml_subset("a:\n  b: [x, 'y']\n  c:\n    - 1\n    - \"two\"  # c\nd: e\n")
    assert doc == {"a": {"b": ["x", "y"], "c": ["1", "two"]}, "d": "e"}


# ---- zenohd ----------------------------------------------------------------------------


def test_zenohd_router_config_loads() -> None:
    import zenoh

    config = zenoh.Config.from_file(str(DEPLOY / "zenohd" / "router.json5"))
    get = lambda key: json.loads(config.get_json(key))  # noqa: E731
    assert get("mode") == "router"
    assert all(e.startswith("tls/") for e in get("listen/endpoints"))
    assert get("scouting/multicast/enabled") is False
    assert get("transport/link/tls/enable_mtls") is True
    for key in ("root_ca_certificate", "listen_certificate", "listen_private_key"):
        assert get(f"transport/link/tls/{key}").startswith("/etc/zenoh/tls/")


# ---- TLS material ----------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    out = tmp_path_factory.mktemp("tls") / "certs"
    subprocess.run(
        [
            str(DEPLOY / "tls" / "make-certs.sh"),
            str(out),
            "--ip",
            "127.0.0.1",
            "--dns",
            "head01.example",
            "--client",
            "worker",
            "--client",
            "monitor",
        ],
        check=True,
        capture_output=True,
        timeout=30,
    )
    return out


def test_make_certs_output(certs: Path) -> None:
    names = {p.name for p in certs.iterdir()}
    assert names == {
        "ca.pem",
        "ca.key",
        "router.pem",
        "router.key",
        "worker.pem",
        "worker.key",
        "monitor.pem",
        "monitor.key",
    }
    for key in certs.glob("*.key"):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
    verify = subprocess.run(
        ["openssl", "verify", "-CAfile", "ca.pem", "router.pem", "worker.pem", "monitor.pem"],
        cwd=certs,
        capture_output=True,
        text=True,
        timeout=10,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr
    san = subprocess.run(
        ["openssl", "x509", "-in", "router.pem", "-noout", "-ext", "subjectAltName"],
        cwd=certs,
        capture_output=True,
        text=True,
        timeout=10,
        check=True,
    ).stdout
    assert "IP Address:127.0.0.1" in san and "DNS:head01.example" in san
    purpose = subprocess.run(
        ["openssl", "x509", "-in", "worker.pem", "-noout", "-ext", "extendedKeyUsage"],
        cwd=certs,
        capture_output=True,
        text=True,
        timeout=10,
        check=True,
    ).stdout
    assert "TLS Web Client Authentication" in purpose
    # idempotent: a second run keeps the existing CA and certificates
    before = (certs / "ca.pem").read_bytes()
    subprocess.run(
        [str(DEPLOY / "tls" / "make-certs.sh"), str(certs)],
        check=True,
        capture_output=True,
        timeout=30,
    )
    assert (certs / "ca.pem").read_bytes() == before


def test_certs_work_for_zenoh_mutual_tls(certs: Path) -> None:
    """The generated files in a real Zenoh mTLS handshake on 127.0.0.1: a client
    with a CA-signed certificate gets a reply; one without is refused."""
    from altraj.common.session import TlsConfig, TransportConfig, open_session

    endpoint = f"tls/127.0.0.1:{_free_port()}"
    router = TransportConfig(
        mode="router",
        listen=(endpoint,),
        tls=TlsConfig(
            root_ca=certs / "ca.pem",
            certificate=certs / "router.pem",
            private_key=certs / "router.key",
            mtls=True,
        ),
    )

    def client(with_cert: bool) -> TransportConfig:
        tls = TlsConfig(
            root_ca=certs / "ca.pem",
            mtls=with_cert,
            certificate=certs / "worker.pem" if with_cert else None,
            private_key=certs / "worker.key" if with_cert else None,
        )
        return TransportConfig(mode="client", connect=(endpoint,), connect_timeout_ms=1000, tls=tls)

    with open_session(router) as r:
        queryable = r.declare_queryable("altraj/tls-test", lambda q: q.reply(q.key_expr, b"ok"))
        try:
            with open_session(client(True)) as c:
                replies = list(c.get("altraj/tls-test", timeout=5.0))
                assert [x.ok.payload.to_bytes() for x in replies if x.ok] == [b"ok"]
            start = time.monotonic()
            with pytest.raises(Exception, match=r"(?i)cannot open|unable"):
                open_session(client(False)).close()
            assert time.monotonic() - start < 10
        finally:
            queryable.undeclare()
