"""A small active-learning study with real OpenFOAM calls, end to end over Zenoh.

``altraj orchestrator`` (listening on a free loopback port) serves the study of
examples/openfoam/study.toml (20 s of the example ascent, 8 DoE + 6 infill points) to
one ``altraj worker --adapter command`` running the OpenFOAM example. The example is
copied to a temporary directory with ``keep_successful = true`` and its work
directories there, so that every job's ``ramp.json`` (the CFD ramp p2/p1) can be
checked against oblique-shock theory and the stored y against the representative model
with that CFD ratio. Calls, wall time and cost per call are printed (``pytest -s``).

Marked ``cfd`` and ``zenoh``; skipped, with the reason, when OpenFOAM is not installed.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from altraj.common.vehicle import VEHICLE
from altraj.orchestrator.config import load_config
from altraj.orchestrator.store import DoeRow, load_study
from altraj.worker.models import gasdynamics as gd
from altraj.worker.models.representative import RepresentativeModel

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "openfoam"
STUDY_CONFIG = EXAMPLE / "study.toml"
ALTRAJ = [sys.executable, "-P", "-m", "altraj.orchestrator.cli"]  # the `altraj` command
TOLERANCE = 0.015  # relative, CFD ramp p2/p1 against theory (as in test_openfoam.py)
STUDY_TIMEOUT_S = 400.0  # 14 calls of ~2-4 s, GP fits and dispatch: ~75 s measured
FAILURE_CLASSES = {"transient", "permanent", "invalid_output"}

pytestmark = [
    pytest.mark.cfd,
    pytest.mark.zenoh,
    pytest.mark.skipif(
        shutil.which("blockMesh") is None or shutil.which("rhoCentralFoam") is None,
        reason="OpenFOAM is not installed (apt-get install openfoam)",
    ),
]


def free_endpoint() -> str:
    """A Zenoh TCP endpoint on a loopback port that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def example_copy(tmp: Path) -> tuple[Path, Path]:
    """The OpenFOAM example copied under ``tmp``, its adapter.toml keeping every work
    directory (in ``tmp/runs``); returns (adapter.toml, workdir root)."""
    copy = tmp / "openfoam"
    shutil.copytree(EXAMPLE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    runs = tmp / "runs"
    text = (copy / "adapter.toml").read_text()
    for key, value in (("workdir_root", json.dumps(str(runs))), ("keep_successful", "true")):
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.MULTILINE)
        assert n == 1, f"adapter.toml: no single {key} line"
    (copy / "adapter.toml").write_text(text)
    return copy / "adapter.toml", runs


@dataclass
class StudyRun:
    """What the study left: its JSON summary, store rows, work dirs, wall time."""

    summary: dict[str, Any]
    rows: list[DoeRow]
    runs: Path
    wall_s: float


def spawn(cmd: list[str], log: Path, **kw: Any) -> subprocess.Popen[bytes]:
    """Start one of the study's processes, stderr to ``log``."""
    env = dict(os.environ, ZENOH_LOG="error")
    with open(log, "wb") as err:
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=err, **kw)


def stop(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM (a worker finishes its job and exits), SIGKILL after 30 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Iterator[StudyRun]:
    """Run the study once: orchestrator plus one OpenFOAM worker, to its budget."""
    tmp = tmp_path_factory.mktemp("cfd-study")
    adapter_toml, runs = example_copy(tmp)
    endpoint = free_endpoint()
    orchestrator_cmd = [
        *ALTRAJ,
        "orchestrator",
        "--study",
        "cfd",
        "--out",
        str(tmp / "cfd.h5"),
        "--listen",
        endpoint,
        "--config",
        str(STUDY_CONFIG),
        "--json",
    ]
    worker_cmd = [
        *ALTRAJ,
        "worker",
        "--adapter",
        "command",
        "--adapter-config",
        str(adapter_toml),
        "--connect",
        endpoint,
        "--study",
        "cfd",
        "--id",
        "cfd-w0",
        "-v",
    ]
    start = time.monotonic()
    orchestrator = spawn(orchestrator_cmd, tmp / "orchestrator.err", stdout=subprocess.PIPE)
    worker = spawn(worker_cmd, tmp / "worker.err", stdin=subprocess.DEVNULL)
    try:
        try:
            out, _ = orchestrator.communicate(timeout=STUDY_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"study not done in {STUDY_TIMEOUT_S} s; logs in {tmp}")
        wall = time.monotonic() - start
        assert orchestrator.returncode == 0, (tmp / "orchestrator.err").read_text()
        stop(worker)
        assert worker.returncode == 0, (tmp / "worker.err").read_text()
        yield StudyRun(json.loads(out), load_study(tmp / "cfd.h5").doe, runs, wall)
    finally:
        for proc in (worker, orchestrator):
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)


def theory_ratio(z: np.ndarray) -> float:
    """Oblique-shock p2/p1 of the ramp, deflection = ramp angle + alpha [NACA1135]."""
    return gd.oblique_shock(z[1], VEHICLE.ramp_angle_rad + math.radians(z[2])).pressure_ratio


def ramp_file(run: StudyRun, row: DoeRow) -> dict[str, float]:
    return json.loads((run.runs / f"{row.job_id}-a{row.attempt}" / "ramp.json").read_text())


def test_study_completes_with_its_budget_of_cfd_calls(study: StudyRun) -> None:
    budget = load_config(STUDY_CONFIG).stop.budget
    calls = study.summary["exact_calls"]
    costs = [row.wall_s for row in study.rows]
    print(
        f"\nCFD study: {calls} calls ({study.summary['failed_calls']} failed), "
        f"{study.summary['iterations']} iterations, study {study.summary['wall_s']:.1f} s, "
        f"processes {study.wall_s:.1f} s; cost per call mean {np.mean(costs):.2f} s, "
        f"min {min(costs):.2f} s, max {max(costs):.2f} s"
    )
    assert study.summary["stop_reason"] == "budget"
    assert calls == budget == len(study.rows)
    assert study.summary["failed_calls"] == sum(not row.ok for row in study.rows)


def test_every_row_is_ok_or_a_classified_failure(study: StudyRun) -> None:
    for row in study.rows:
        if row.ok:
            assert row.worker == "cfd-w0"
            assert np.all(np.isfinite(row.y))
        else:
            assert row.failure_class in FAILURE_CLASSES, row
            assert row.message, row
    assert sum(row.ok for row in study.rows) >= len(study.rows) - 1  # ~0 failures measured


def test_cfd_ramp_pressure_matches_theory_and_reaches_the_store(study: StudyRun) -> None:
    """Every job's ramp p2/p1 is within 1.5 % of theory, and the stored y is the
    representative model with that CFD ratio (so the CFD went end to end)."""
    model = RepresentativeModel()
    errors = []
    for row in (r for r in study.rows if r.ok):
        ramp = ramp_file(study, row)
        theory = theory_ratio(row.z)
        errors.append(ramp["pressure_ratio"] / theory - 1.0)
        assert ramp["pressure_ratio"] == pytest.approx(theory, rel=TOLERANCE), row.job_id
        expected = model.evaluate_point(row.z, ramp_pressure_ratio=ramp["pressure_ratio"])
        np.testing.assert_allclose(row.y, expected, rtol=1e-12, atol=0)
    print(
        f"\nramp p2/p1 CFD vs theory over {len(errors)} calls: "
        f"mean {np.mean(errors):+.2%}, from {min(errors):+.2%} to {max(errors):+.2%}"
    )
