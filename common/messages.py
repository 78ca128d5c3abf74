"""Wire messages of the Zenoh protocol: pydantic models, JSON on the wire.

Every message carries ``schema_version`` (1) and a ``kind`` tag. Incoming bytes
go through :func:`decode`, which checks the size cap before parsing and turns
anything invalid (bad JSON, unknown field, wrong version, NaN/inf, wrong shape)
into a :class:`MessageError` with a one-line reason. Never pickle. Field
meanings and units are documented in docs/protocol.md.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from typing import Annotated, Any, Literal, TypeVar, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    JsonValue,
    TypeAdapter,
    ValidationError,
    model_validator,
)

from altraj.common.failures import FailureClass
from altraj.common.keys import NAME_PATTERN

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 1 << 20  # 1 MiB: checked before any parsing
MAX_MESSAGE_CHARS = 4096
MAX_LOG_TAIL_CHARS = 64 * 1024

Name = Annotated[str, Field(pattern=f"^{NAME_PATTERN}$")]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Z6 = tuple[Finite, Finite, Finite, Finite, Finite, Finite]
Y4 = tuple[Finite, Finite, Finite, Finite]
Scalar = str | int | float | bool


class MessageError(ValueError):
    """Bytes that are not a valid message of the expected kind; ``reason`` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Message(BaseModel):
    """Base of every wire message: strict, frozen, no unknown fields, finite floats."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    schema_version: Literal[1] = SCHEMA_VERSION

    def encode(self) -> bytes:
        """The JSON bytes of this message (what ``model_dump_json`` gives, encoded, without
        its wrapper and the str round trip: ~1 µs less, twice per job)."""
        return self.__pydantic_serializer__.to_json(self)


class JobRequest(Message):
    """A worker asks for work (payload of a get on the jobs key)."""

    kind: Literal["job_request"] = "job_request"
    worker_id: Name
    capabilities: dict[str, Scalar] = Field(default_factory=dict)


class Job(Message):
    """One evaluation leased to the asking worker for ``lease_s`` seconds."""

    kind: Literal["job"] = "job"
    job_id: Name
    z: Z6
    attempt: int = Field(ge=1)
    lease_id: Name
    lease_s: float = Field(gt=0, allow_inf_nan=False)


class NoJob(Message):
    """No job right now: ask again after ``retry_after_s`` seconds."""

    kind: Literal["no_job"] = "no_job"
    retry_after_s: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    paused: bool = False
    reason: str = Field(default="", max_length=MAX_MESSAGE_CHARS)


class Failure(BaseModel):
    """A classified failure of one evaluation (see altraj.common.failures)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    failure_class: FailureClass
    message: str = Field(max_length=MAX_MESSAGE_CHARS)
    log_tail: str = Field(default="", max_length=MAX_LOG_TAIL_CHARS)


class Result(Message):
    """The outcome of one leased job: ``y`` on success, ``failure`` otherwise.

    ``z`` echoes the job's input so the orchestrator can check it; ``want_job``
    asks for the next job in the ack (saves one round trip per job).
    """

    kind: Literal["result"] = "result"
    job_id: Name
    lease_id: Name
    worker_id: Name
    attempt: int = Field(ge=1)
    z: Z6
    y: Y4 | None = None
    failure: Failure | None = None
    wall_s: float = Field(ge=0, allow_inf_nan=False)
    want_job: bool = False
    capabilities: dict[str, Scalar] = Field(default_factory=dict)
    diagnostics: dict[str, Scalar] = Field(default_factory=dict, max_length=64)

    @model_validator(mode="after")
    def _exactly_one_outcome(self) -> Result:
        if (self.y is None) == (self.failure is None):
            raise ValueError("a result carries exactly one of y and failure")
        return self


AckStatus = Literal["accepted", "duplicate", "rejected"]


class Ack(Message):
    """The orchestrator's answer to a result, sent only once the result is durable.

    ``accepted``: recorded now; ``duplicate``: this job was already recorded;
    ``rejected``: not recorded, never will be (``reason`` says why). All three
    are final: the worker stops re-sending. ``job`` is the next job if asked.
    """

    kind: Literal["ack"] = "ack"
    job_id: Name | None  # None when the result could not even be parsed
    status: AckStatus
    reason: str = Field(default="", max_length=MAX_MESSAGE_CHARS)
    job: Job | None = None


class Cancel(Message):
    """The orchestrator revokes a lease: its job was recorded finished under another
    one, so a result under this lease would only be a ``duplicate``. Put on the
    worker's cancel key (may be lost) and answered to a :class:`LeaseCheck`."""

    kind: Literal["cancel"] = "cancel"
    job_id: Name
    lease_id: Name
    reason: str = Field(default="", max_length=MAX_MESSAGE_CHARS)


class LeaseCheck(Message):
    """A worker asks whether the lease it computes under is still live (payload of a
    get on the leases key, while a job runs)."""

    kind: Literal["lease_check"] = "lease_check"
    job_id: Name
    lease_id: Name
    worker_id: Name


class LeaseLive(Message):
    """The answer to a :class:`LeaseCheck` when a result under the lease would still
    be accepted; a revoked lease is answered with a :class:`Cancel`."""

    kind: Literal["lease_live"] = "lease_live"
    job_id: Name
    lease_id: Name


class Progress(Message):
    """A progress event (pub/sub, may be lost); ``seq`` increases by one per event."""

    kind: Literal["progress"] = "progress"
    study: Name
    seq: int = Field(ge=0)
    time: float = Field(allow_inf_nan=False)
    event: str = Field(max_length=64)
    data: dict[str, JsonValue] = Field(default_factory=dict)


class Finished(Message):
    """The study has ended (put on the finished key, may be lost): ``reason`` is its stop
    reason (``"stopped"``: a stop on request, which ``--resume`` may continue)."""

    kind: Literal["finished"] = "finished"
    study: Name
    reason: str = Field(max_length=MAX_MESSAGE_CHARS)


class WorkerStatus(BaseModel):
    """One live worker as the dispatcher sees it."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    worker_id: Name
    job_id: Name | None = None
    capabilities: dict[str, Scalar] = Field(default_factory=dict)


class DispatcherStatus(BaseModel):
    """Job and worker counters of the dispatcher."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    queued: int = Field(ge=0)
    running: int = Field(ge=0)
    done: int = Field(ge=0)
    failed: int = Field(ge=0)
    requeued: int = Field(ge=0)
    rejected: int = Field(ge=0)
    duplicates: int = Field(ge=0)
    revoked: int = Field(default=0, ge=0)  # leases revoked because their job finished
    paused: bool
    workers: list[WorkerStatus]  # at most a few hundred: see workers_live
    workers_live: int = Field(default=0, ge=0)  # every live worker, listed or not


class Status(Message):
    """The status snapshot answered on the status key (the truth; progress is a hint)."""

    kind: Literal["status"] = "status"
    study: Name
    time: float = Field(allow_inf_nan=False)
    dispatcher: DispatcherStatus
    study_status: dict[str, JsonValue] = Field(default_factory=dict)


ControlCommand = Literal["pause", "resume", "stop"]


class Control(Message):
    """A command to the orchestrator (payload of a get on the control key)."""

    kind: Literal["control"] = "control"
    command: ControlCommand
    reason: str = Field(default="", max_length=MAX_MESSAGE_CHARS)


class ControlReply(Message):
    """The orchestrator's answer to a control command."""

    kind: Literal["control_reply"] = "control_reply"
    command: ControlCommand
    ok: bool
    paused: bool
    message: str = Field(default="", max_length=MAX_MESSAGE_CHARS)


_JOB_INPUT: TypeAdapter[tuple[str, tuple[float, ...]]] = TypeAdapter(tuple[Name, Z6])


def check_job_input(job_id: str, z: Any) -> tuple[float, ...]:
    """``z`` as the tuple a :class:`Job` carries, if ``job_id`` and ``z`` (6 finite
    floats) are valid there; else a ``ValidationError`` (a ``ValueError``). The same
    checks as building a ``Job`` (its ``Name`` and ``Z6`` fields), without the rest."""
    return _JOB_INPUT.validate_python((job_id, z))[1]


# -- direct writers of the three per-job messages -------------------------------------
# A job costs the dispatcher a Job and an Ack and the worker a Result. Building the
# pydantic model only to serialise it costs several times the JSON itself, and far
# more between two Zenoh sends, when the validators' code and data are out of the CPU
# caches (measured in docs/benchmarks.md, "Dispatch (issue 15, 2026-12-21 evening)").
# These write the same JSON document straight from values that are valid by
# construction: Names checked where they entered (``check_job_input``, the decoded
# Job or Result, ``check_name``), so their characters need no escaping; finite floats
# (``repr`` of a finite float is valid JSON and round-trips exactly); free text through
# ``json.dumps``. Tests decode each writer's output and compare it with the model built
# from the same values (hypothesis-generated). Incoming bytes always go through decode().

_TRUE_FALSE = ("false", "true")


def json_float(x: float) -> str:
    """A finite float as JSON text (``repr``: exact round trip); ValueError if not finite."""
    text = float.__repr__(float(x))
    if text in ("inf", "-inf", "nan"):
        raise ValueError(f"not a finite number: {text}")
    return text


def _floats(values: Sequence[float]) -> str:
    """A JSON array of floats already checked finite (z of a submitted job, a checked y)."""
    return f"[{','.join(map(float.__repr__, values))}]"  # TypeError if one is no float


def _text(value: str) -> str:
    return json.dumps(value)  # ASCII: any str encodes, a lone surrogate too


def json_object(values: Mapping[str, Scalar]) -> str:
    """A JSON object of JSON scalars (capabilities, diagnostics); ValueError on NaN/inf."""
    return json.dumps(values, allow_nan=False, separators=(",", ":"))


def job_json(job_id: str, z: Sequence[float], attempt: int, lease_id: str, lease_s: str) -> str:
    """The JSON of ``Job(job_id=..., z=..., ...)``: ``job_id`` and ``lease_id`` Names,
    ``z`` 6 finite floats, ``attempt`` >= 1, ``lease_s`` the :func:`json_float` of a
    positive duration [s]."""
    return (
        f'{{"schema_version":1,"kind":"job","job_id":"{job_id}","z":{_floats(z)},'
        f'"attempt":{int(attempt)},"lease_id":"{lease_id}","lease_s":{lease_s}}}'
    )


def ack_json(
    job_id: str | None, status: AckStatus, reason: str = "", job: str | None = None
) -> bytes:
    """The bytes of ``Ack(job_id=..., status=..., reason=..., job=...)``: ``job_id`` a
    Name or None, ``job`` a :func:`job_json` or None; ``reason`` is cut to its cap."""
    name = "null" if job_id is None else f'"{job_id}"'
    text = _text(reason[:MAX_MESSAGE_CHARS]) if reason else '""'
    return (
        f'{{"schema_version":1,"kind":"ack","job_id":{name},"status":"{status}",'
        f'"reason":{text},"job":{"null" if job is None else job}}}'
    ).encode()


def result_json(
    job: Job,
    worker_id: str,
    *,
    y: Sequence[float] | None,
    failure: Failure | None,
    wall_s: float,
    want_job: bool,
    capabilities: str,
    diagnostics: Mapping[str, Scalar],
) -> bytes:
    """The bytes of the :class:`Result` of ``job`` (a decoded, valid Job) from the Name
    ``worker_id``: exactly one of ``y`` (4 finite floats) and ``failure``; ``wall_s`` >= 0
    [s]; ``capabilities`` a :func:`json_object`; ``diagnostics`` JSON scalars."""
    if (y is None) == (failure is None):
        raise ValueError("a result carries exactly one of y and failure")
    outcome = (
        f'"y":{_floats(y)},"failure":null'
        if failure is None
        else f'"y":null,"failure":{failure.__pydantic_serializer__.to_json(failure).decode()}'
    )
    return (
        f'{{"schema_version":1,"kind":"result","job_id":"{job.job_id}",'
        f'"lease_id":"{job.lease_id}","worker_id":"{worker_id}","attempt":{job.attempt},'
        f'"z":{_floats(job.z)},{outcome},"wall_s":{json_float(wall_s)},'
        f'"want_job":{_TRUE_FALSE[bool(want_job)]},"capabilities":{capabilities},'
        f'"diagnostics":{json_object(diagnostics) if diagnostics else "{}"}}}'
    ).encode()


M = TypeVar("M", bound=Message)
Bytes = bytes | bytearray | memoryview | None


def decode(kind: type[M], data: Bytes) -> M:
    """Parse ``data`` as a message of type ``kind`` or raise :class:`MessageError` (the
    model's validator itself: ``model_validate_json`` only wraps it in argument checks)."""
    return _decode(kind.__pydantic_validator__.validate_json, data, kind.__name__)


def decode_job_reply(data: Bytes) -> Job | NoJob:
    """Parse the reply to a pull: a :class:`Job` or a :class:`NoJob`."""
    return _decode(_one_of(Job, NoJob).validate_json, data, "Job or NoJob")


def decode_lease_reply(data: Bytes) -> LeaseLive | Cancel:
    """Parse the reply to a lease check: a :class:`LeaseLive` or a :class:`Cancel`."""
    return _decode(_one_of(LeaseLive, Cancel).validate_json, data, "LeaseLive or Cancel")


def _decode(validate: Callable[[bytes], Any], data: Bytes, name: str) -> Any:
    if data is None:
        raise MessageError(f"empty payload, expected {name}")
    if len(data) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"payload of {len(data)} bytes exceeds the {MAX_PAYLOAD_BYTES} cap")
    try:
        return validate(bytes(data))
    except ValidationError as exc:
        raise MessageError(f"invalid {name}: {_first_error(exc)}") from None


@cache
def _one_of(*kinds: type[Message]) -> TypeAdapter[Any]:
    """A validator of any of ``kinds``, told apart by their ``kind`` tag."""
    return TypeAdapter(Annotated[Union[kinds], Field(discriminator="kind")])  # noqa: UP007


def _first_error(exc: ValidationError) -> str:
    errors = exc.errors(include_url=False)
    first = errors[0]
    where = ".".join(str(p) for p in first["loc"]) or "message"
    more = f" (+{len(errors) - 1} more)" if len(errors) > 1 else ""
    return _printable(f"{_printable(where)[:100]}: {first['msg']}{more}")


def _printable(text: str) -> str:
    """``text`` with control characters escaped: a reason goes into one log line, and
    a field name comes from the wire (a newline in it must not forge a log line)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
