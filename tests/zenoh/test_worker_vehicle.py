"""The study's [vehicle] reaches the workers (docs/protocol.md, "The study's vehicle"):
a representative worker adopts it, a worker pinned to another vehicle refuses in one line."""

from __future__ import annotations

import socket
import subprocess
import sys

import numpy as np
import pytest

from altraj.common.processes import altraj_command
from altraj.orchestrator.config import load_config
from altraj.orchestrator.reference import exact_model
from altraj.orchestrator.store import load_study

pytestmark = pytest.mark.zenoh

HEAVY = "[vehicle]\ndry_mass_kg = 9000.0\n[stop]\nbudget = 22\n"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_workers_of_altraj_run_model_the_studys_vehicle(tmp_path):
    config_path = tmp_path / "heavy.toml"
    config_path.write_text(HEAVY)
    out = tmp_path / "heavy.h5"
    cmd = altraj_command("run", "--config", str(config_path), "--out", str(out), "--quiet")
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    z, y = load_study(out).ok_arrays()
    assert len(z) >= 20
    heavy = exact_model(load_config(config_path))
    np.testing.assert_allclose(y, heavy.evaluate(z), rtol=1e-12, atol=1e-12)
    default = exact_model(load_config(None))
    assert not np.allclose(y[:, 2], default.evaluate(z)[:, 2], rtol=1e-6)  # Cm: the c.g.


def test_a_worker_pinned_to_another_vehicle_refuses_in_one_line(tmp_path):
    config_path = tmp_path / "heavy.toml"
    config_path.write_text(HEAVY)
    pinned = tmp_path / "adapter.toml"
    pinned.write_text("[adapter.vehicle]\ndry_mass_kg = 7000.0\n")
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    orchestrator = subprocess.Popen(
        altraj_command(
            "orchestrator",
            "--study",
            "veh",
            "--config",
            str(config_path),
            "--quiet",
            "--out",
            str(tmp_path / "veh.h5"),
            "--listen",
            endpoint,
        ),
        stderr=subprocess.DEVNULL,
    )
    try:
        worker = subprocess.run(
            [
                sys.executable,
                "-m",
                "altraj.worker.service",
                "--study",
                "veh",
                "--connect",
                endpoint,
                "--adapter-config",
                str(pinned),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert worker.returncode == 2
        err = worker.stderr
        # one error line; a loaded machine may add the "waiting for the router" notice
        errors = [line for line in err.splitlines() if "error" in line]
        assert "Traceback" not in err and len(errors) == 1, err
        assert "dry_mass_kg is 7000 here but 9000 in the study" in errors[0]
    finally:
        orchestrator.kill()
        orchestrator.wait()
