"""Hypothesis strategies shared by the fuzz tests: hostile payloads for the wire messages.

Every payload is built from a *valid* message of the target kind, then broken in
one way (a field replaced by a value of another type, a huge or non-finite
number, a field dropped, an unknown field, another schema version), or is plain
random bytes / random JSON. Breaking valid messages reaches deep validators that
random bytes never would.
"""

from __future__ import annotations

import json
from typing import Any

from hypothesis import strategies as st

from altraj.common.messages import (
    Ack,
    Cancel,
    Control,
    ControlReply,
    DispatcherStatus,
    Failure,
    Finished,
    Job,
    JobRequest,
    LeaseCheck,
    LeaseLive,
    Message,
    NoJob,
    Progress,
    Result,
    Status,
    WorkerStatus,
)
from altraj.worker.adapters.base import FailureClass

Z = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
_JOB = Job(job_id="j0", z=Z, attempt=1, lease_id="e.1", lease_s=30.0)
_STATUS = DispatcherStatus(
    queued=1, running=1, done=0, failed=0, requeued=0, rejected=0, duplicates=0, paused=False,
    workers=[WorkerStatus(worker_id="w", job_id="j0", capabilities={"pid": 1})],
)  # fmt: skip
VALID: dict[type[Message], Message] = {
    JobRequest: JobRequest(worker_id="w1", capabilities={"adapter": "x", "pid": 3}),
    Job: _JOB,
    NoJob: NoJob(retry_after_s=0.5, reason="queue empty"),
    Result: Result(
        job_id="j0",
        lease_id="e.1",
        worker_id="w1",
        attempt=1,
        z=Z,
        y=(1.0, 2.0, 3.0, 4.0),
        wall_s=0.1,
        want_job=True,
    ),
    Ack: Ack(job_id="j0", status="accepted", job=_JOB),
    Progress: Progress(study="s1", seq=3, time=1.0, event="job", data={"job_id": "j0"}),
    Status: Status(study="s1", time=1.0, dispatcher=_STATUS, study_status={"iteration": 2}),
    Control: Control(command="pause", reason="lunch"),
    ControlReply: ControlReply(command="pause", ok=True, paused=True),
    Cancel: Cancel(job_id="j0", lease_id="e.1", reason="job j0 already done"),
    LeaseCheck: LeaseCheck(job_id="j0", lease_id="e.1", worker_id="w1"),
    LeaseLive: LeaseLive(job_id="j0", lease_id="e.1"),
    Finished: Finished(study="s1", reason="budget"),
}
FAILED_RESULT = Result(
    job_id="j0", lease_id="e.1", worker_id="w1", attempt=1, z=Z, wall_s=0.1,
    failure=Failure(failure_class=FailureClass.PERMANENT, message="diverged"),
)  # fmt: skip

# values of every JSON type, including the hostile ones
HUGE_INTS = st.integers(min_value=-(10**300), max_value=10**300)
NUMBERS = st.one_of(
    HUGE_INTS,
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 5e-324, 0.0, -0.0, 2**63, -(2**63) - 1]),
)
SCALARS = st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=40))


def _containers(inner: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    return st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner, max_size=6)


JSON_VALUES = st.recursive(SCALARS, _containers, max_leaves=20)


def _paths(value: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a node of a JSON document (dict keys and list indices)."""
    out = [prefix] if prefix else []
    if isinstance(value, dict):
        for key, child in value.items():
            out += _paths(child, (*prefix, key))
    elif isinstance(value, list):
        for i, child in enumerate(value):
            out += _paths(child, (*prefix, i))
    return out


def _parent(doc: Any, path: tuple[Any, ...]) -> Any:
    for step in path[:-1]:
        doc = doc[step]
    return doc


@st.composite
def broken_document(draw: st.DrawFn, kind: type[Message]) -> Any:
    """The JSON document of a valid ``kind`` message, broken in one drawn way."""
    doc = VALID[kind].model_dump(mode="json")
    if kind is Result and draw(st.booleans()):
        doc = FAILED_RESULT.model_dump(mode="json")
    how = draw(st.sampled_from(["replace", "drop", "unknown", "version", "whole"]))
    if how == "whole":
        return draw(JSON_VALUES)
    if how == "version":
        doc["schema_version"] = draw(st.one_of(st.integers(), JSON_VALUES))
        return doc
    if how == "unknown":
        doc[draw(st.text(min_size=1, max_size=12))] = draw(JSON_VALUES)
        return doc
    path = draw(st.sampled_from(_paths(doc)))
    parent = _parent(doc, path)
    if how == "drop":
        del parent[path[-1]]
    else:
        parent[path[-1]] = draw(JSON_VALUES)
    return doc


def encoded(doc: Any) -> bytes:
    """JSON bytes, with NaN / Infinity written as the (invalid JSON) literals."""
    return json.dumps(doc, allow_nan=True).encode()


def hostile_payloads(kind: type[Message]) -> st.SearchStrategy[bytes]:
    """Broken messages of ``kind``, random JSON, random bytes and truncated messages."""
    valid = VALID[kind].encode()
    return st.one_of(
        broken_document(kind).map(encoded),
        JSON_VALUES.map(encoded),
        st.binary(max_size=256),
        st.integers(min_value=0, max_value=len(valid) - 1).map(lambda n: valid[:n]),
    )
