"""What the distributed commands print, and when a worker exits (real processes,
real Zenoh on 127.0.0.1)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
from zenoh_cluster import ENV, ROOT, free_endpoint, wait_for

pytestmark = [pytest.mark.zenoh, pytest.mark.slow]
ALTRAJ = [sys.executable, "-m", "altraj.orchestrator.cli"]


def _spawn(args, err_path, procs):
    err = open(err_path, "wb")  # noqa: SIM115  (closed with the process)
    proc = subprocess.Popen([*ALTRAJ, *args], cwd=ROOT, env=ENV, stderr=err, stdout=err)
    procs.append(proc)
    return proc


@pytest.fixture
def procs():
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
            p.wait(5)


def test_orchestrator_announces_and_workers_exit_when_the_study_finishes(tmp_path, procs):
    endpoint = free_endpoint()
    orch_err = tmp_path / "orch.err"
    orch = _spawn(
        [
            "orchestrator",
            "--study",
            "lines",
            "--out",
            str(tmp_path / "s.h5"),
            "--listen",
            endpoint,
            "--budget",
            "22",
        ],
        orch_err,
        procs,
    )
    wait_for(lambda: b"listening on" in orch_err.read_bytes(), 60, "the orchestrator's line")
    first = orch_err.read_text().splitlines()[0]
    assert first == (
        f"altraj orchestrator: study 'lines' listening on {endpoint}, store {tmp_path / 's.h5'}"
    )
    worker = _spawn(
        [
            "worker",
            "--connect",
            endpoint,
            "--study",
            "lines",
            "--id",
            "w-exit",
            "-v",
            "--cost",
            "0.2",
        ],
        tmp_path / "w.err",
        procs,
    )
    wait_for(lambda: b"connected to" in (tmp_path / "w.err").read_bytes(), 60, "the connect line")
    stayer = _spawn(
        [
            "worker",
            "--connect",
            endpoint,
            "--study",
            "lines",
            "--id",
            "w-stay",
            "--stay",
            "--cost",
            "0.2",
        ],
        tmp_path / "stay.err",
        procs,
    )
    wait_for(lambda: b"connected to" in (tmp_path / "stay.err").read_bytes(), 60, "its line")
    assert orch.wait(120) == 0
    assert worker.wait(30) == 0  # exits by itself once the study has finished
    log = (tmp_path / "w.err").read_text().splitlines()
    assert log[0].startswith(f"altraj worker w-exit: connected to {endpoint}, study 'lines'")
    assert "finished (budget)" in log[-1]
    jobs = [line for line in log if " INFO job " in line]
    assert len(jobs) >= 1
    time.sleep(2.0)
    assert stayer.poll() is None  # --stay: still serving after the study finished


def test_run_listens_where_asked_and_refuses_a_taken_port(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run(
            [*ALTRAJ, "run", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "x.h5")],
            cwd=tmp_path,
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert f"--listen tcp/127.0.0.1:{port}: cannot listen there" in out.stderr
    endpoint = free_endpoint()
    out = subprocess.run(
        [
            *ALTRAJ,
            "run",
            "--workers",
            "1",
            "--budget",
            "22",
            "--listen",
            endpoint,
            "--out",
            str(tmp_path / "r.h5"),
        ],
        cwd=tmp_path,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr
    assert f"altraj run: 1 workers on {endpoint}" in out.stderr
    assert f"altraj monitor --connect {endpoint} --study local" in out.stderr
    assert "Evaluation budget reached: 22 of 22 exact calls." in out.stdout
