"""The direct writers of the per-job messages (common/messages.py: ``job_json``,
``ack_json``, ``result_json``) against the pydantic models they stand for, on
hypothesis-generated values; the dispatcher's lease tokens; two wrong inputs the model
used to refuse only when a job was leased or acknowledged (a router and dispatcher in
the test process, 127.0.0.1 only, for the dispatcher test)."""

from __future__ import annotations

import json
import math
import re
import string
from collections.abc import Iterator

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st
from zenoh_cluster import ResultQuery, serving_one_job

from altraj.common.failures import FailureClass
from altraj.common.keys import NAME_PATTERN, StudyKeys
from altraj.common.messages import (
    MAX_MESSAGE_CHARS,
    Ack,
    Failure,
    Job,
    JobRequest,
    MessageError,
    Result,
    ack_json,
    decode,
    decode_job_reply,
    job_json,
    json_float,
    json_object,
    result_json,
)
from altraj.orchestrator.dispatcher import Dispatcher, DispatcherConfig, _LeaseTokens
from altraj.orchestrator.evaluator import EvaluationResult

pytestmark = pytest.mark.zenoh

names = st.from_regex(re.compile(f"^{NAME_PATTERN}$"), fullmatch=True)
finite = st.floats(allow_nan=False, allow_infinity=False)
texts = st.text(max_size=40)  # quotes, backslashes, control and non-ASCII characters
scalars = st.one_of(st.booleans(), st.integers(-(2**53), 2**53), finite, st.text(max_size=20))
scalar_dicts = st.dictionaries(st.text(max_size=12), scalars, max_size=6)
zs = st.tuples(*[finite] * 6)
ys = st.tuples(*[finite] * 4)
failures = st.builds(
    Failure,
    failure_class=st.sampled_from(list(FailureClass)),
    message=texts,
    log_tail=texts,
)


@st.composite
def jobs(draw: st.DrawFn) -> Job:
    return Job(
        job_id=draw(names),
        z=draw(zs),
        attempt=draw(st.integers(1, 10**6)),
        lease_id=draw(names),
        lease_s=draw(st.floats(min_value=1e-9, max_value=1e9)),
    )


def _job_json(job: Job) -> str:
    return job_json(job.job_id, job.z, job.attempt, job.lease_id, json_float(job.lease_s))


@settings(max_examples=200, deadline=None)
@given(job=jobs())
def test_job_json_is_the_job_message(job: Job) -> None:
    assert decode(Job, _job_json(job).encode()) == job
    assert json.loads(_job_json(job)) == json.loads(job.encode())


@settings(max_examples=200, deadline=None)
@given(
    job_id=st.one_of(st.none(), names),
    status=st.sampled_from(["accepted", "duplicate", "rejected"]),
    reason=st.one_of(texts, st.text(min_size=MAX_MESSAGE_CHARS, max_size=MAX_MESSAGE_CHARS + 9)),
    job=st.one_of(st.none(), jobs()),
)
def test_ack_json_is_the_ack_message(
    job_id: str | None, status: str, reason: str, job: Job | None
) -> None:
    """Equal to the model with the reason cut to its cap (the model refuses a longer one)."""
    written = ack_json(job_id, status, reason, None if job is None else _job_json(job))  # type: ignore[arg-type]
    expected = Ack(job_id=job_id, status=status, reason=reason[:MAX_MESSAGE_CHARS], job=job)  # type: ignore[arg-type]
    assert decode(Ack, written) == expected


@settings(max_examples=200, deadline=None)
@given(
    job=jobs(),
    worker_id=names,
    outcome=st.one_of(ys, failures),
    wall_s=st.floats(min_value=0, max_value=1e9),
    want_job=st.booleans(),
    capabilities=scalar_dicts,
    diagnostics=scalar_dicts,
)
def test_result_json_is_the_result_message(
    job: Job,
    worker_id: str,
    outcome: tuple[float, ...] | Failure,
    wall_s: float,
    want_job: bool,
    capabilities: dict,
    diagnostics: dict,
) -> None:
    y, failure = (None, outcome) if isinstance(outcome, Failure) else (outcome, None)
    written = result_json(
        job,
        worker_id,
        y=y,
        failure=failure,
        wall_s=wall_s,
        want_job=want_job,
        capabilities=json_object(capabilities),
        diagnostics=diagnostics,
    )
    expected = Result(
        job_id=job.job_id,
        lease_id=job.lease_id,
        worker_id=worker_id,
        attempt=job.attempt,
        z=job.z,
        y=y,
        failure=failure,
        wall_s=wall_s,
        want_job=want_job,
        capabilities=capabilities,
        diagnostics=diagnostics,
    )
    assert decode(Result, written) == expected


def test_the_writers_refuse_what_the_models_refuse() -> None:
    job = Job(job_id="j", z=(1, 2, 3, 4, 5, 6), attempt=1, lease_id="l", lease_s=1)
    for bad in (math.inf, -math.inf, math.nan):
        with pytest.raises(ValueError, match="not a finite number"):
            json_float(bad)
    with pytest.raises(ValueError, match="Out of range float values"):
        json_object({"x": math.nan})
    common = {"wall_s": 0.0, "want_job": False, "capabilities": "{}", "diagnostics": {}}
    with pytest.raises(ValueError, match="exactly one of y and failure"):
        result_json(job, "w", y=None, failure=None, **common)
    failure = Failure(failure_class=FailureClass.PERMANENT, message="m")
    with pytest.raises(ValueError, match="exactly one of y and failure"):
        result_json(job, "w", y=(1.0, 2.0, 3.0, 4.0), failure=failure, **common)
    with pytest.raises(TypeError):  # not floats: the caller's values were not checked
        job_json("j", (1, 2, 3, 4, 5, 6), 1, "l", "1.0")


def test_text_that_is_no_unicode_still_goes_out_and_is_refused_in_one_line() -> None:
    """A lone surrogate (``str`` of bytes decoded with surrogateescape, e.g. a solver's
    output quoted in a diagnostic or a reason) is written escaped, never raising while
    the result or ack is written; the reader refuses it with one clear message."""
    job = Job(job_id="j", z=(1, 2, 3, 4, 5, 6), attempt=1, lease_id="l", lease_s=1)
    common = {"wall_s": 0.0, "want_job": False, "capabilities": "{}"}
    written = result_json(
        job,
        "w",
        y=(1.0, 2.0, 3.0, 4.0),
        failure=None,
        **common,
        diagnostics={"solver": "bad \udc80 byte"},
    )
    with pytest.raises(MessageError, match=r"invalid Result: .*surrogate"):
        decode(Result, written)
    with pytest.raises(MessageError, match=r"invalid Ack: .*surrogate"):
        decode(Ack, ack_json("j", "rejected", "bad \udc80 byte"))


def test_lease_tokens_are_unique_128_bit_hex_across_draws() -> None:
    tokens = _LeaseTokens()
    drawn = [tokens.draw() for _ in range(3 * _LeaseTokens.TOKENS_PER_DRAW + 5)]
    assert len(set(drawn)) == len(drawn)
    assert all(len(t) == 32 and set(t) <= set(string.hexdigits.lower()) for t in drawn)


def test_an_infinite_lease_time_is_refused_at_configuration() -> None:
    """It passed the check (> 0) and then failed every Job message (not finite)."""
    with pytest.raises(ValueError, match="lease_s must be finite"):
        DispatcherConfig(lease_s=math.inf)


KEYS = StudyKeys("lean")
Z = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]


@pytest.fixture
def served() -> Iterator[tuple[Dispatcher, zenoh.Session, list[EvaluationResult]]]:
    """A dispatcher serving one job, x, and a client session that is worker a."""
    with serving_one_job(KEYS, Z) as served:
        yield served


def test_a_transient_failure_with_a_long_message_is_acknowledged(
    served: tuple[Dispatcher, zenoh.Session, list[EvaluationResult]],
) -> None:
    """The ack of a transient failure says "transient failure, job re-queued: " and the
    worker's message, which may use the whole message cap: the ack's reason is cut to
    the cap (the Ack model refused it: no ack went out, the worker re-sent forever)."""
    dispatcher, client, recorded = served
    request = JobRequest(worker_id="a").encode()
    replies = [r for r in client.get(KEYS.jobs, payload=request, timeout=10.0) if r.ok is not None]
    job = decode_job_reply(replies[0].ok.payload.to_bytes())
    assert isinstance(job, Job)
    failure = Failure(failure_class=FailureClass.TRANSIENT, message="m" * MAX_MESSAGE_CHARS)
    result = Result(
        job_id="x", lease_id=job.lease_id, worker_id="a", attempt=1, z=Z, failure=failure, wall_s=1
    )
    query = ResultQuery(result)
    with dispatcher._serve:  # as the results thread hands over a batch
        dispatcher._on_results([query])
    assert len(query.replies) == 1
    ack = decode(Ack, query.replies[0])
    assert ack.status == "accepted" and len(ack.reason) == MAX_MESSAGE_CHARS
    assert ack.reason.startswith("transient failure, job re-queued: m")
    assert not recorded and dispatcher.queued_count() == 1  # re-queued, attempt 2
