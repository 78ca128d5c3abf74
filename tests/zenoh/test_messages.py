"""Wire messages: round trips and every kind of rejection; study key validation.

No network here; marked ``zenoh`` like the rest of the package.
"""

from __future__ import annotations

import json

import pytest

from altraj.common.keys import InvalidNameError, StudyKeys
from altraj.common.messages import (
    MAX_PAYLOAD_BYTES,
    Ack,
    Control,
    Failure,
    Job,
    JobRequest,
    MessageError,
    NoJob,
    Result,
    check_job_input,
    decode,
    decode_job_reply,
)
from altraj.worker.adapters.base import FailureClass

pytestmark = pytest.mark.zenoh

JOB = Job(job_id="j1", z=(1, 2, 3, 4, 5, 6), attempt=1, lease_id="ab.1", lease_s=10)
RESULT = Result(
    job_id="j1", lease_id="ab.1", worker_id="w", attempt=1, z=JOB.z, y=(1, 2, 3, 4), wall_s=0.5
)


@pytest.mark.parametrize(
    "message",
    [
        JOB,
        NoJob(retry_after_s=1, paused=True, reason="paused"),
        JobRequest(worker_id="w-1", capabilities={"adapter": "x", "pid": 3}),
        RESULT,
        RESULT.model_copy(
            update={
                "y": None,
                "failure": Failure(failure_class=FailureClass.PERMANENT, message="m"),
            }
        ),
        Ack(job_id="j1", status="accepted", job=JOB),
        Control(command="pause"),
    ],
)
def test_round_trip(message) -> None:
    assert decode(type(message), message.encode()) == message


def test_job_reply_is_job_or_no_job() -> None:
    assert decode_job_reply(JOB.encode()) == JOB
    assert isinstance(decode_job_reply(NoJob().encode()), NoJob)


def _edit(**changes: object) -> bytes:
    data = json.loads(RESULT.model_dump_json())
    data.update(changes)
    return json.dumps(data).encode()


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"{oops", "Invalid JSON"),
        (None, "empty payload"),
        (b" " * (MAX_PAYLOAD_BYTES + 1), "exceeds"),
        (_edit(schema_version=2), "schema_version"),
        (_edit(kind="job"), "kind"),
        (_edit(extra=1), "extra"),
        (_edit(y=[1, 2, 3]), "y"),
        (_edit(z=[1, 2, 3, 4, 5, 6, 7]), "z"),
        (_edit(y=[1e999, 0, 0, 0]), "finite"),
        (json.dumps(json.loads(RESULT.model_dump_json())).replace("1.0,", "NaN,", 1).encode(), "z"),
        (_edit(y=None), "exactly one"),
        (_edit(job_id="a/b"), "job_id"),
        (_edit(wall_s=-1), "wall_s"),
    ],
)
def test_rejections(payload: bytes | None, reason: str) -> None:
    with pytest.raises(MessageError, match=reason):
        decode(Result, payload)


@pytest.mark.parametrize("name", ["", "a/b", "a*", "$x", "has space", "x" * 129])
def test_bad_study_names(name: str) -> None:
    with pytest.raises(InvalidNameError, match="invalid study name"):
        StudyKeys(name)


def test_keys() -> None:
    keys = StudyKeys("demo")
    assert keys.jobs == "altraj/demo/jobs"
    assert keys.worker("w1") == "altraj/demo/workers/w1"
    assert keys.worker_id_of("altraj/demo/workers/w1") == "w1"
    assert keys.worker_id_of("altraj/other/workers/w1") is None


@pytest.mark.parametrize(
    ("job_id", "z"),
    [
        ("j1", [1.0, 0, 0, 0, 0, 0]),
        ("j1", (1, 2, 3, 4, 5, 6)),
        ("j 1", [1.0] * 6),  # not a key chunk
        ("", [1.0] * 6),
        ("j1", [1.0] * 5),
        ("j1", [1.0] * 7),
        ("j1", [float("nan")] + [0.0] * 5),
        ("j1", [float("inf")] + [0.0] * 5),
        ("j1", ["x"] + [0.0] * 5),
    ],
)
def test_check_job_input_accepts_exactly_what_a_job_accepts(job_id: str, z: list) -> None:
    """The dispatcher's submit check agrees with building the Job itself (the oracle)."""
    try:
        expected = Job(job_id=job_id, z=z, attempt=1, lease_id="l1", lease_s=1.0).z
    except ValueError:
        expected = None
    try:
        got = check_job_input(job_id, z)
    except ValueError:
        got = None
    assert got == expected
    assert got is None or all(type(v) is float for v in got)
