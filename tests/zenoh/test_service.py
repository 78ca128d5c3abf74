"""Real processes over Zenoh on 127.0.0.1: delivery, failures, rejections, signals."""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pytest
import zenoh
from zenoh_cluster import Cluster, wait_for
from zenoh_fake_adapter import expected_y

from altraj.common.keys import StudyKeys
from altraj.common.messages import Ack, Job, JobRequest, Result, Status, decode, decode_job_reply

pytestmark = pytest.mark.zenoh
KEYS = StudyKeys("s1")


def _get(session: zenoh.Session, key: str, payload: bytes, timeout: float = 5.0) -> bytes:
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
    raise AssertionError(f"no reply on {key}")


def _status(session: zenoh.Session) -> Status:
    return decode(Status, _get(session, KEYS.status, b""))


def _running_on(session: zenoh.Session, worker_id: str) -> str | None:
    workers = {w.worker_id: w.job_id for w in _status(session).dispatcher.workers}
    return workers.get(worker_id)


def _check_exactly_once(study: dict, n_jobs: int) -> None:
    returned = study["returned"]
    assert sorted(r["job_id"] for r in returned) == sorted(f"j{i}" for i in range(n_jobs))
    assert study["recorded_counts"] == {f"j{i}": 1 for i in range(n_jobs)}
    assert study["pending"] == []
    for r in returned:
        if r["y"] is not None:
            np.testing.assert_array_equal(r["y"], expected_y(np.array(r["z"])))


def test_all_jobs_once_and_studies_do_not_mix(cluster: Cluster) -> None:
    # --linger: a drain worker that connects only after the 15 jobs are done (a slow
    # start on a loaded machine) still finds the router, is told "no job" and exits.
    cluster.start_orchestrator("--jobs", "15", "--bad", "--linger", "3", studies=("s1", "s2"))
    workers = [cluster.start_worker(f"a{i}", "--drain", study="s1") for i in range(2)]
    workers.append(cluster.start_worker("b0", "--drain", study="s2"))
    summary = cluster.summary()
    for study, own in (("s1", {"a0", "a1"}), ("s2", {"b0"})):
        _check_exactly_once(summary[study], 15)
        assert {r["worker"] for r in summary[study]["returned"]} <= own
        bad = next(r for r in summary[study]["returned"] if r["job_id"] == "j0")
        assert bad["failure_class"] == "permanent" and "ZeroDivisionError" in bad["log_tail"]
    assert [w.wait(10) for w in workers] == [0, 0, 0]  # drained, and survived the bad job


def test_killed_worker_job_reruns_and_late_worker_gets_work(cluster: Cluster) -> None:
    cluster.start_orchestrator("--jobs", "6")
    client = cluster.open_client()
    victim = cluster.start_worker("victim", "--cost", "0.3")
    wait_for(lambda: _running_on(client, "victim") is not None, 10, "victim to hold a job")
    victim.send_signal(signal.SIGKILL)
    late = cluster.start_worker("late", "--drain", "--cost", "0.05")
    summary = cluster.summary()["s1"]
    _check_exactly_once(summary, 6)
    assert any(r["worker"] == "late" and r["attempt"] == 2 for r in summary["returned"])
    assert summary["status"]["requeued"] >= 1
    assert late.wait(10) == 0


def test_bad_results_rejected_and_service_carries_on(cluster: Cluster) -> None:
    cluster.start_orchestrator("--jobs", "4", "--linger", "0.5")
    client = cluster.open_client()
    _token = client.liveliness().declare_token(KEYS.worker("intruder"))  # registered
    request = JobRequest(worker_id="intruder").encode()
    job = decode_job_reply(_get(client, KEYS.jobs, request))
    assert isinstance(job, Job)
    good = Result(
        job_id=job.job_id,
        lease_id=job.lease_id,
        worker_id="intruder",
        attempt=job.attempt,
        z=job.z,
        y=tuple(expected_y(np.array(job.z))),
        wall_s=0.0,
    )
    nan = json.loads(good.model_dump_json())
    nan_bytes = json.dumps(nan).replace(str(nan["y"][0]), "NaN", 1).encode()
    bad_payloads = {
        "garbage": b"{not json",
        "oversized": b" " * (2 << 20),
        "nan": nan_bytes,
        "unknown job": good.model_copy(update={"job_id": "nope"}).encode(),
        "wrong worker": good.model_copy(update={"worker_id": "thief"}).encode(),
        "wrong lease": good.model_copy(update={"lease_id": job.lease_id + "9"}).encode(),
        "wrong z": good.model_copy(update={"z": (0.0,) * 6}).encode(),
        "version": good.encode().replace(b'"schema_version":1', b'"schema_version":2'),
    }
    for what, payload in bad_payloads.items():
        ack = decode(Ack, _get(client, KEYS.results, payload))
        assert ack.status == "rejected", what
    assert decode(Ack, _get(client, KEYS.results, good.encode())).status == "accepted"
    assert decode(Ack, _get(client, KEYS.results, good.encode())).status == "duplicate"
    worker = cluster.start_worker("honest", "--drain")
    summary = cluster.summary()["s1"]
    _check_exactly_once(summary, 4)
    assert summary["status"]["rejected"] == len(bad_payloads)
    assert len(summary["rejections"]) == len(bad_payloads)
    assert worker.wait(10) == 0


def test_sigterm_finishes_current_job_then_exits(cluster: Cluster) -> None:
    cluster.start_orchestrator("--jobs", "3")
    client = cluster.open_client()
    worker = cluster.start_worker("term", "--cost", "1.0")
    wait_for(lambda: _running_on(client, "term") is not None, 10, "a job on the worker")
    job_id = _running_on(client, "term")
    worker.send_signal(signal.SIGTERM)
    assert worker.wait(5) == 0
    cluster.start_worker("rest", "--drain")
    summary = cluster.summary()["s1"]
    _check_exactly_once(summary, 3)
    finished = next(r for r in summary["returned"] if r["job_id"] == job_id)
    assert finished["worker"] == "term" and finished["attempt"] == 1


def test_frozen_worker_job_reruns_and_late_result_is_refused(cluster: Cluster) -> None:
    cluster.start_orchestrator("--jobs", "3", "--lease-s", "1.0", "--linger", "2.5")
    client = cluster.open_client()
    frozen = cluster.start_worker("frozen", "--cost", "0.5")
    wait_for(lambda: _running_on(client, "frozen") is not None, 10, "a job on the worker")
    frozen.send_signal(signal.SIGSTOP)
    time.sleep(1.5)  # past the job's 1 s deadline
    cluster.start_worker("thawed-not", "--drain", "--cost", "0.05")
    wait_for(lambda: _status(client).dispatcher.queued == 0, 10, "the re-queued job to be taken")
    frozen.send_signal(signal.SIGCONT)
    summary = cluster.summary()["s1"]
    _check_exactly_once(summary, 3)
    status = summary["status"]
    assert status["requeued"] >= 1
    assert status["rejected"] + status["duplicates"] >= 1  # the late result was refused
    frozen.send_signal(signal.SIGTERM)
    assert frozen.wait(10) in (0, 143)


def test_a_revoked_in_process_job_is_discarded_not_sent(cluster: Cluster) -> None:
    """A client takes j0 and vanishes (token gone past the 0.5 s grace): j0 is re-issued
    to a real worker running an in-process 4 s model. The client's original result
    then lands and is accepted: the worker's lease is revoked, its call (which cannot
    be interrupted) runs to its end and is discarded, never sent as a duplicate."""
    cluster.start_orchestrator("--jobs", "1", "--reconnect-grace", "0.5", "--linger", "1")
    with cluster.open_client() as session:
        token = session.liveliness().declare_token(KEYS.worker("orig"))
        pull = JobRequest(worker_id="orig").encode()
        found: list[Job] = []

        def pulled() -> bool:
            reply = decode_job_reply(_get(session, KEYS.jobs, pull))
            found.extend([reply] if isinstance(reply, Job) else [])
            return bool(found)

        wait_for(pulled, 10, "the client's job")
        job = found[0]
        token.undeclare()  # gone: after the grace, the job is re-issued
        worker = cluster.start_worker("w1", "--cost", "4")
        wait_for(lambda: _running_on(session, "w1") == job.job_id, 20, "the copy on w1")
        original = Result(
            job_id=job.job_id, lease_id=job.lease_id, worker_id="orig", attempt=job.attempt,
            z=job.z, y=tuple(expected_y(np.array(job.z))), wall_s=1.0,
        )  # fmt: skip
        assert decode(Ack, _get(session, KEYS.results, original.encode())).status == "accepted"
    summary = cluster.summary()["s1"]
    assert summary["recorded_counts"] == {job.job_id: 1}
    assert [r["worker"] for r in summary["returned"]] == ["orig"]
    assert summary["status"]["revoked"] == 1 and summary["status"]["duplicates"] == 0
    discarded = f"job {job.job_id} discarded"
    wait_for(lambda: discarded in cluster.log("w1"), 10, "the copy discarded")
    assert "duplicate" not in cluster.log("w1")
    assert worker.poll() is None  # it went on asking for work
