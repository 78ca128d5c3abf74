"""Results that must not be recorded, sent to a running ``altraj orchestrator`` by hand.

The test process plays a worker with the protocol messages directly (a Zenoh
client session: a get on the jobs key, then gets on the results key).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from fault_cluster import FaultCluster, assert_invariants

from altraj.bench.faults import AuditedAdapter, journal_of
from altraj.common.keys import StudyKeys
from altraj.common.messages import Ack, Job, JobRequest, Result, decode, decode_job_reply
from altraj.orchestrator.store import load_study

pytestmark = pytest.mark.zenoh
_TOKENS: list[object] = []  # liveliness tokens of the hand-played workers


def _pull(faults: FaultCluster, worker_id: str) -> tuple[Job, Result]:
    """Pull one job as registered worker ``worker_id`` (its liveliness token declared,
    kept until teardown) and compute its result (logged like a worker's)."""
    keys = StudyKeys(faults.study)
    session = faults.open_client()
    _TOKENS.append(session.liveliness().declare_token(keys.worker(worker_id)))
    job = decode_job_reply(faults.ask(session, keys.jobs, JobRequest(worker_id=worker_id).encode()))
    assert isinstance(job, Job), job
    adapter = AuditedAdapter(faults.evaluations, journal_of(faults.store))
    try:
        y = adapter.evaluate(np.array(job.z), job_id=job.job_id, attempt=job.attempt)
    finally:
        adapter.close()
    result = Result(
        job_id=job.job_id,
        lease_id=job.lease_id,
        worker_id=worker_id,
        attempt=job.attempt,
        z=job.z,
        y=tuple(y),
        wall_s=0.0,
    )
    return job, result


def test_the_same_result_twice_is_recorded_once(faults: FaultCluster) -> None:
    """A worker that sends its result twice: the first ack says accepted, the second
    duplicate (logged); the job is journaled finished once and is in the DoE once."""
    faults.configure(budget=16, initial_points=8)
    faults.start_study()
    job, result = _pull(faults, "twice")
    session, results = faults.sessions[-1], StudyKeys(faults.study).results
    first = decode(Ack, faults.ask(session, results, result.encode()))
    assert (first.status, first.job_id) == ("accepted", job.job_id)
    assert faults.finished_ids() == [job.job_id]
    second = decode(Ack, faults.ask(session, results, result.encode()))
    assert (second.status, second.job_id) == ("duplicate", job.job_id), second
    assert faults.finished_ids() == [job.job_id]
    for i in range(2):
        faults.start_model_worker(f"w{i}", cost_s=0.05)
    summary = faults.finish()
    assert_invariants(faults.store, faults.evaluations)
    assert summary["exact_calls"] == 16
    assert faults.finished_ids().count(job.job_id) == 1
    assert [r.worker for r in load_study(faults.store).doe if r.job_id == job.job_id] == ["twice"]
    assert f"duplicate result job={job.job_id} worker=twice" in faults.run_log()


def test_malformed_oversized_and_unknown_results_are_rejected_and_logged(
    faults: FaultCluster,
) -> None:
    """Garbage on the results key (bad JSON, empty, 2 MiB, another schema version, NaN,
    unknown job id, a z that is not the job's, a stale lease) and on the jobs and
    control keys: each is answered with a rejection (or a reply error), logged on the
    orchestrator's stderr, never recorded; the orchestrator keeps serving and completes."""
    faults.configure(budget=16, initial_points=8)
    faults.start_study()
    job, good = _pull(faults, "intruder")
    session, keys = faults.sessions[-1], StudyKeys(faults.study)
    as_json = json.loads(good.model_dump_json())
    nan = json.dumps(as_json).replace(json.dumps(as_json["y"][0]), "NaN", 1).encode()
    bad = {
        "garbage": b"{not json",
        "empty": b"",
        "oversized": b"[" * (2 << 20),
        "version": good.encode().replace(b'"schema_version":1', b'"schema_version":7'),
        "nan": nan,
        "unknown job": good.model_copy(update={"job_id": "no-such-job"}).encode(),
        "wrong z": good.model_copy(update={"z": (0.0,) * 6}).encode(),
        "stale lease": good.model_copy(
            update={"worker_id": "thief", "lease_id": job.lease_id + "9"}
        ).encode(),
    }
    for what, payload in bad.items():
        ack = decode(Ack, faults.ask(session, keys.results, payload))
        assert ack.status == "rejected", (what, ack)
    for key in (keys.jobs, keys.control):
        replies = list(session.get(key, payload=b"\xff garbage", timeout=5.0))
        assert replies and all(r.ok is None for r in replies), key  # reply errors only
    assert faults.finished_ids() == []  # nothing recorded
    assert faults.orchestrator.poll() is None
    rejected = re.findall(r"rejected result job=\S+ worker=\S+: (.*)", faults.run_log())
    assert len(rejected) >= len(bad), rejected
    assert decode(Ack, faults.ask(session, keys.results, good.encode())).status == "accepted"
    for i in range(2):
        faults.start_model_worker(f"w{i}", cost_s=0.05)
    summary = faults.finish()
    assert_invariants(faults.store, faults.evaluations)
    assert summary["exact_calls"] == 16
    assert "Traceback" not in faults.run_log()
