"""Two studies on one Zenoh router: jobs, results and workers never mix."""

from __future__ import annotations

from pathlib import Path

import pytest
from fault_cluster import FaultCluster, assert_invariants
from zenoh_cluster import free_endpoint

from altraj.bench.faults import orchestrator_command
from altraj.common.keys import StudyKeys
from altraj.common.messages import Control, ControlReply, decode
from altraj.orchestrator.store import load_study

pytestmark = pytest.mark.zenoh


def test_two_orchestrators_on_one_router_do_not_mix_jobs(
    faults: FaultCluster, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """Study f1's orchestrator listens; study f2's (another seed, so the same job ids
    name other points) is a router connected to it (--connect); all four workers
    connect to the first. Each DoE holds only its own workers' rows and each value was
    computed for that study's point. While f1 is paused (its embedded router must
    outlive f2), a second orchestrator for f1 refuses to start."""
    other = FaultCluster(tmp_path, "f2")
    request.addfinalizer(other.kill_all)
    for study in (faults, other):
        study.configure(budget=16, initial_points=8)
    faults.start_study()
    other.start_study("--seed", "5", listen=other.endpoint, connect=[faults.endpoint])
    for study in (faults, other):
        for i in range(2):
            study.start_model_worker(f"{study.study}-w{i}", cost_s=0.1, connect=faults.endpoint)
    faults.wait_finished(2)
    other.wait_finished(2)  # both studies under way together
    control = faults.open_client(), StudyKeys("f1").control
    paused = decode(ControlReply, faults.ask(*control, Control(command="pause").encode()))
    assert paused.ok and paused.paused
    second = faults.start(
        orchestrator_command(
            "f1", tmp_path / "f1-second.h5", free_endpoint(), connect=[faults.endpoint]
        ),
        "f1-second",
    )
    assert second.wait(60) == 2
    assert "another orchestrator already serves study 'f1'" in faults.log("f1-second")
    assert other.finish()["exact_calls"] == 16
    resumed = decode(ControlReply, faults.ask(*control, Control(command="resume").encode()))
    assert resumed.ok and not resumed.paused
    assert faults.finish()["exact_calls"] == 16
    for study in (faults, other):
        assert_invariants(study.store, study.evaluations)  # y computed by this study's workers
        rows = load_study(study.store).doe
        assert {r.worker for r in rows} <= set(study.workers), study.study
    z1 = {r.job_id: tuple(r.z) for r in load_study(faults.store).doe}
    z2 = {r.job_id: tuple(r.z) for r in load_study(other.store).doe}
    shared = z1.keys() & z2.keys()
    assert shared and all(z1[j] != z2[j] for j in shared)  # same ids, other points
