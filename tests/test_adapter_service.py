"""Adapters through real processes over Zenoh on 127.0.0.1 (issue 16 acceptance): a
worker with another adapter than the study declares exits 2 in one line; a hanging
Python callable ends at its timeout, is retried, and the study goes on; every stored
row records the adapter that computed it; ``worker -v`` logs each job."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from altraj.orchestrator.store import load_study
from altraj.worker.adapters.registry import adapter_identity
from altraj.worker.adapters.spec import options_from_file

ROOT = Path(__file__).resolve().parents[1]
ALTRAJ = [sys.executable, "-P", "-m", "altraj.orchestrator.cli"]

pytestmark = pytest.mark.zenoh

STUDY = """
[integrator]
t_final_s = 10.0
[infill]
initial_points = 6
[stop]
rule = "budget"
budget = 8
"""

HANGMOD = """
import time
from pathlib import Path
from altraj.worker.models.representative import evaluate_point

def model(z, marker):
    if not Path(marker).exists():  # the first call hangs, as a deadlocked library would
        Path(marker).write_text("hung once")
        time.sleep(120)
    return evaluate_point(z)
"""


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def procs():
    started: list[subprocess.Popen[bytes]] = []
    yield started
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


def spawn(procs, cmd, log: Path, **kw) -> subprocess.Popen[bytes]:
    env = dict(os.environ, ZENOH_LOG="error")
    with open(log, "wb") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=err, stdin=subprocess.DEVNULL, **kw)
    procs.append(proc)
    return proc


def test_wrong_adapter_refused_hanging_callable_retried_study_finishes(tmp_path, procs):
    (tmp_path / "hangmod.py").write_text(textwrap.dedent(HANGMOD))
    (tmp_path / "study.toml").write_text(STUDY)
    adapter_toml = tmp_path / "hang.toml"
    adapter_toml.write_text(
        "[adapter]\n"
        'target = "hangmod:model"\n'
        'sys_path = ["."]\n'
        "timeout_s = 2.0\n"
        "kill_grace_s = 1.0\n"
        f"options = {{ marker = {json.dumps(str(tmp_path / 'hung'))} }}\n"
    )
    adapter_args = ["--adapter", "python", "--adapter-config", str(adapter_toml)]
    endpoint = free_endpoint()
    orchestrator = spawn(
        procs,
        [
            *ALTRAJ,
            "orchestrator",
            "--study",
            "ad",
            "--out",
            str(tmp_path / "ad.h5"),
            "--listen",
            endpoint,
            "--config",
            str(tmp_path / "study.toml"),
            "--json",
            *adapter_args,
        ],
        tmp_path / "orchestrator.err",
        stdout=subprocess.PIPE,
    )
    worker = [*ALTRAJ, "worker", "--study", "ad", "--connect", endpoint]
    wrong = spawn(procs, [*worker, "--id", "wrong", "--quiet"], tmp_path / "wrong.err")
    assert wrong.wait(60) == 2, (tmp_path / "wrong.err").read_text()
    text = (tmp_path / "wrong.err").read_text()
    errors = [line for line in text.splitlines() if "error" in line]  # besides "waiting..."
    assert len(errors) == 1 and "Traceback" not in text, text
    assert errors[0].startswith("altraj worker: error:"), errors
    assert "declares adapter 'python 0.1.0" in errors[0] and "runs 'representative" in errors[0]

    right = spawn(procs, [*worker, *adapter_args, "--id", "right", "-v"], tmp_path / "right.err")
    out, _ = orchestrator.communicate(timeout=300)
    assert orchestrator.returncode == 0, (tmp_path / "orchestrator.err").read_text()
    summary = json.loads(out)
    assert summary["exact_calls"] == 8 and summary["failed_calls"] == 0
    try:  # a worker exits by itself when its study finishes
        right.wait(30)
    except subprocess.TimeoutExpired:
        right.send_signal(signal.SIGTERM)
        right.wait(30)
    assert right.returncode == 0
    log = (tmp_path / "right.err").read_text()
    assert "timed out after 2 s" in log and log.count("done in") >= 8

    rows = load_study(tmp_path / "ad.h5").doe
    identity = adapter_identity("python", options_from_file(adapter_toml))
    assert {r.adapter for r in rows} == {identity}
    assert {r.worker for r in rows} == {"right"}
    assert max(r.attempt for r in rows) >= 2  # the hung job, retried


def test_sigterm_during_a_long_decision_exits_promptly(tmp_path, procs):
    """The decision after the DoE samples 3000 band trajectories (minutes); SIGTERM
    one second into it ends the orchestrator without waiting for it (well under a
    second on an idle machine; the bound leaves room for interpreter and session
    teardown on a loaded one: 1.08 s was seen at load 15 on 2 cores), the store
    readable."""
    (tmp_path / "study.toml").write_text(STUDY + "band_samples = 3000\n")
    endpoint = free_endpoint()
    orchestrator = spawn(
        procs,
        [
            *ALTRAJ,
            "orchestrator",
            "--study",
            "long",
            "--out",
            str(tmp_path / "long.h5"),
            "--listen",
            endpoint,
            "--config",
            str(tmp_path / "study.toml"),
            "--json",
        ],
        tmp_path / "orchestrator.err",
        stdout=subprocess.PIPE,
    )
    spawn(
        procs,
        [*ALTRAJ, "worker", "--study", "long", "--connect", endpoint, "-v", "--id", "w"],
        tmp_path / "worker.err",
    )
    deadline = time.monotonic() + 120
    while (tmp_path / "worker.err").read_text().count("done in") < 6:
        assert time.monotonic() < deadline and orchestrator.poll() is None
        time.sleep(0.1)
    time.sleep(1.5)  # well inside the decision
    assert orchestrator.poll() is None
    start = time.monotonic()
    orchestrator.send_signal(signal.SIGTERM)
    out, _ = orchestrator.communicate(timeout=30)
    elapsed = time.monotonic() - start
    assert orchestrator.returncode == 0, (tmp_path / "orchestrator.err").read_text()
    assert json.loads(out)["stop_reason"] == "stopped"
    print(f"\norchestrator exited {elapsed:.3f} s after SIGTERM in a decision")
    assert elapsed < 3.0, f"exited {elapsed:.2f} s after SIGTERM"
    assert len(load_study(tmp_path / "long.h5").doe) == 6
