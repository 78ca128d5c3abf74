"""Fuzzing altraj.common.messages.decode: a message or a MessageError."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import VALID, hostile_payloads

from altraj.common.messages import (
    MAX_PAYLOAD_BYTES,
    Job,
    Message,
    MessageError,
    NoJob,
    Result,
    decode,
    decode_job_reply,
)

EXAMPLES = 150  # per message kind: about 2 s each on a loaded 2-vCPU machine
KINDS = sorted(VALID, key=lambda k: k.__name__)


def _decode_or_reason(kind: type[Message], data: bytes) -> Message | str:
    """The decoded message, or the reason of its MessageError (any other exception fails)."""
    try:
        message = decode(kind, data)
    except MessageError as exc:
        assert isinstance(exc.reason, str) and exc.reason and exc.reason == str(exc)
        return exc.reason
    assert isinstance(message, kind)
    return message


def _all_floats(value: object) -> list[float]:
    if isinstance(value, float):
        return [value]
    if isinstance(value, dict):
        return [f for v in value.values() for f in _all_floats(v)]
    if isinstance(value, list | tuple):
        return [f for v in value for f in _all_floats(v)]
    return []


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.__name__)
def test_valid_messages_round_trip(kind: type[Message]) -> None:
    assert decode(kind, VALID[kind].encode()) == VALID[kind]
    assert VALID[kind].encode() == VALID[kind].model_dump_json().encode()  # pydantic's JSON


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.__name__)
def test_hostile_payloads_give_only_message_errors(kind: type[Message]) -> None:
    @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(data=hostile_payloads(kind))
    def check(data: bytes) -> None:
        outcome = _decode_or_reason(kind, data)
        if isinstance(outcome, Message):  # whatever got through is finite and re-encodable
            assert all(math.isfinite(f) for f in _all_floats(outcome.model_dump()))
            assert decode(kind, outcome.encode()) == outcome

    check()


@given(data=st.one_of(hostile_payloads(Job), hostile_payloads(NoJob)))
@settings(max_examples=EXAMPLES, deadline=None)
def test_job_reply_decoder(data: bytes) -> None:
    try:
        assert isinstance(decode_job_reply(data), Job | NoJob)
    except MessageError as exc:
        assert exc.reason


@pytest.mark.parametrize(
    "data",
    [
        None,
        b"",
        b"\xff\xfe\x00",
        b"[" * 100_000 + b"]" * 100_000,  # deep nesting
        b'{"a":' * 50_000 + b"1" + b"}" * 50_000,
        b'{"schema_version": 1, "kind": "result", "attempt": 1' + b"0" * 5000 + b"}",
        b'{"schema_version": 1e400}',
        b" " * MAX_PAYLOAD_BYTES + b"{}",  # over the cap, before parsing
        bytes(MAX_PAYLOAD_BYTES + 1),
    ],
    ids=[
        "none",
        "empty",
        "not-utf8",
        "deep-list",
        "deep-object",
        "5000-digits",
        "1e400",
        "cap+2",
        "cap+1",
    ],
)
def test_pathological_payloads(data: bytes | None) -> None:
    for kind in KINDS:
        assert isinstance(_decode_or_reason(kind, data), str)  # type: ignore[arg-type]


def test_oversized_payload_is_refused_before_parsing() -> None:
    padded = VALID[Result].encode()[:-1] + b" " * MAX_PAYLOAD_BYTES + b"}"
    reason = _decode_or_reason(Result, padded)
    assert isinstance(reason, str) and "cap" in reason


@pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity", b"1e400", b"-1e999"])
def test_non_finite_numbers_never_decode(literal: bytes) -> None:
    text = VALID[Result].encode().replace(b'"y":[1.0', b'"y":[' + literal, 1)
    assert b"[" + literal in text
    reason = _decode_or_reason(Result, text)
    assert isinstance(reason, str) and "y" in reason


def test_reason_is_one_line_whatever_the_field_names() -> None:
    doc = {**VALID[Result].model_dump(mode="json"), "\n2026-01-01 forged log line": 1}
    reason = _decode_or_reason(Result, json.dumps(doc).encode())
    assert isinstance(reason, str) and "\n" not in reason
