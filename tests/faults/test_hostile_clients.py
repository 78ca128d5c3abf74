"""Clients that are not (honest) workers, against a running ``altraj orchestrator``
(issue 13, items 4 and 5): a burst of pulls from sessions without a liveliness token,
and forged or replayed results. The test process plays them with protocol messages.
"""

from __future__ import annotations

import pytest
from fault_cluster import FaultCluster, assert_invariants
from zenoh_cluster import wait_for

from altraj.common.keys import StudyKeys
from altraj.common.messages import (
    MAX_PAYLOAD_BYTES,
    Ack,
    Job,
    JobRequest,
    NoJob,
    Result,
    Status,
    decode,
    decode_job_reply,
)

pytestmark = pytest.mark.zenoh
PHANTOM_PULLS = 3000


def test_a_burst_of_phantom_pulls_neither_stalls_the_study_nor_grows_the_status(
    faults: FaultCluster,
) -> None:
    """3,000 pulls under 3,000 made-up worker ids, no liveliness token: none gets a job
    (each is answered NoJob "not a registered worker"), the two real workers finish the
    study, and the status reply counts only them, far under its size cap."""
    faults.configure(budget=14, initial_points=8)
    faults.start_study()
    session, keys = faults.open_client(), StudyKeys(faults.study)
    faults.ask(session, keys.status, b"")  # the orchestrator serves
    pending = [
        session.get(keys.jobs, payload=JobRequest(worker_id=f"ph{i}").encode(), timeout=10.0)
        for i in range(PHANTOM_PULLS)
    ]
    for i in range(2):
        faults.start_model_worker(f"w{i}", cost_s=0.05)
    answers = [reply for handler in pending[:200] for reply in handler]
    jobs = [r for r in answers if r.ok is not None]
    assert all(isinstance(decode_job_reply(r.ok.payload.to_bytes()), NoJob) for r in jobs)
    raw = faults.ask(session, keys.status, b"")
    status = decode(Status, raw)
    assert len(raw) < MAX_PAYLOAD_BYTES // 10
    assert {w.worker_id for w in status.dispatcher.workers} <= {"w0", "w1"}
    summary = faults.finish()
    assert summary["exact_calls"] == 14
    assert_invariants(faults.store, faults.evaluations)


def test_forged_and_replayed_results_are_never_accepted(faults: FaultCluster) -> None:
    """A registered "thief" pulls a job; then: its result under a made-up lease, under a
    real worker's id with the thief's lease, and under the real worker's id with a
    made-up lease are rejected; its honest result is accepted once, its replay is a
    duplicate; the study completes with the real workers' results only besides it."""
    faults.configure(budget=12, initial_points=8)
    faults.start_study()
    session, keys = faults.open_client(), StudyKeys(faults.study)
    token = session.liveliness().declare_token(keys.worker("thief"))
    try:
        job = decode_job_reply(
            faults.ask(session, keys.jobs, JobRequest(worker_id="thief").encode())
        )
        assert isinstance(job, Job), job
        honest = Result(
            job_id=job.job_id, lease_id=job.lease_id, worker_id="thief", attempt=1,
            z=job.z, y=(1.0, 2.0, 3.0, 4.0), wall_s=0.0,
        )  # fmt: skip
        forged = {
            "made-up lease": honest.model_copy(update={"lease_id": "00000000.1"}),
            "another worker's id": honest.model_copy(update={"worker_id": "w0"}),
            "made-up lease, real id": honest.model_copy(
                update={"worker_id": "w0", "lease_id": "0" * 32}
            ),
        }
        faults.start_model_worker("w0", cost_s=0.05)
        wait_for(lambda: len(faults.finished_ids()) >= 1, 30, "w0 at work")
        for what, result in forged.items():
            ack = decode(Ack, faults.ask(session, keys.results, result.encode()))
            assert ack.status == "rejected", (what, ack)
        assert job.job_id not in faults.finished_ids()
        assert decode(Ack, faults.ask(session, keys.results, honest.encode())).status == (
            "accepted"
        )
        replay = decode(Ack, faults.ask(session, keys.results, honest.encode()))
        assert replay.status == "duplicate"
    finally:
        token.undeclare()
    summary = faults.finish()
    assert summary["exact_calls"] == 12
    assert faults.finished_ids().count(job.job_id) == 1
    assert "Traceback" not in faults.run_log()
