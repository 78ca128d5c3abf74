"""Fuzzing a running dispatcher through real Zenoh gets on its five queryables.

One router session (the orchestrator) and one client session (the attacker) on
127.0.0.1 for the whole module. Whatever the payload, the dispatcher answers
(an error reply with a reason, a NoJob, a rejected Ack, a Status, a Cancel), logs every
rejection with its reason, never records anything, and keeps serving.
"""

from __future__ import annotations

import pytest
from fuzz_support import KEYS, Target, ask
from hypothesis import HealthCheck, given, settings
from strategies import VALID, hostile_payloads

from altraj.common.messages import (
    Ack,
    Cancel,
    Control,
    ControlReply,
    JobRequest,
    LeaseCheck,
    Result,
    Status,
    decode,
    decode_job_reply,
    decode_lease_reply,
)

pytestmark = pytest.mark.zenoh
EXAMPLES = 200  # per key: each is one real round trip (~10 ms)


def _assert_alive(target: Target) -> None:
    """The dispatcher still answers, and never hit an unexpected exception."""
    status, _ = ask(target, KEYS.status, b"")
    assert len(status) == 1 and decode(Status, status[0]).study == KEYS.study
    failures = [m for m in target.log.messages() if m.startswith("dispatcher failed")]
    assert failures == [], failures
    # valid pulls that never return a result burn their job's attempts (recorded as
    # failures): legitimate; a fuzzed *result* must never be recorded as an outcome
    assert all(r.y is None and "gave up" in r.message for r in target.recorded)


SLOW = {"max_examples": EXAMPLES, "deadline": None, "suppress_health_check": list(HealthCheck)}


@given(payload=hostile_payloads(Result))
@settings(**SLOW)
def test_results_key(target: Target, payload: bytes) -> None:
    ok, err = ask(target, KEYS.results, payload)
    assert err == [] and len(ok) == 1
    ack = decode(Ack, ok[0])
    assert ack.status == "rejected" and ack.reason  # no lease was ever handed out for these
    assert target.dispatcher.rejections[-1].reason == ack.reason
    assert any(ack.reason in m for m in target.log.messages() if m.startswith("rejected result"))
    _assert_alive(target)


@given(payload=hostile_payloads(JobRequest))
@settings(**SLOW)
def test_jobs_key(target: Target, payload: bytes) -> None:
    ok, err = ask(target, KEYS.jobs, payload)
    assert len(ok) + len(err) == 1
    if err:  # refused: the reason is in the reply and in the log
        assert err[0] and any(err[0] in m for m in target.log.messages())
    else:  # a valid request: a Job or a NoJob
        decode_job_reply(ok[0])
    _assert_alive(target)


@given(payload=hostile_payloads(LeaseCheck))
@settings(**SLOW)
def test_leases_key(target: Target, payload: bytes) -> None:
    """A lease check has no side effect: a valid one names no lease ever issued, so it
    is answered Cancel; anything else gets an error reply with the reason."""
    ok, err = ask(target, KEYS.leases, payload)
    assert len(ok) + len(err) == 1
    if err:
        assert err[0].startswith("invalid LeaseCheck") or "payload" in err[0]
    else:
        assert isinstance(decode_lease_reply(ok[0]), Cancel)
    _assert_alive(target)


@given(payload=hostile_payloads(Control))
@settings(**SLOW)
def test_control_key(target: Target, payload: bytes) -> None:
    ok, err = ask(target, KEYS.control, payload)
    assert len(ok) + len(err) == 1
    if err:  # the reason travels in the error reply (the dispatcher does not log it)
        assert err[0].startswith("invalid Control") or "payload" in err[0]
    else:
        decode(ControlReply, ok[0])
    ask(target, KEYS.control, Control(command="resume").encode())
    _assert_alive(target)


@given(payload=hostile_payloads(Status))
@settings(**SLOW)
def test_status_key_ignores_its_payload(target: Target, payload: bytes) -> None:
    ok, err = ask(target, KEYS.status, payload)
    assert err == [] and len(ok) == 1
    decode(Status, ok[0])


def test_long_unknown_field_is_still_acknowledged(target: Target) -> None:
    """A reason longer than an Ack may carry is truncated, not a handler crash."""
    payload = VALID[Result].encode()[:-1] + b',"' + b"x" * 5000 + b'":1}'
    ok, _ = ask(target, KEYS.results, payload)
    assert len(ok) == 1 and decode(Ack, ok[0]).status == "rejected"
