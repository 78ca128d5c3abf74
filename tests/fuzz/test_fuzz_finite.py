"""Non-finite adapter outputs never reach the GP: stopped on the worker by
``checked_output``, and again by the dispatcher's result validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fuzz_support import KEYS, Target, ask
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from altraj.common.messages import Ack, JobRequest, Result, decode, decode_job_reply
from altraj.worker.adapters.base import AdapterFailure, FailureClass, checked_output

ANY_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@given(y=arrays(np.float64, st.integers(0, 6), elements=ANY_FLOATS))
@settings(max_examples=300, deadline=None)
def test_checked_output_passes_only_four_finite_values(y: np.ndarray) -> None:
    try:
        out = checked_output(y)
    except AdapterFailure as exc:
        assert exc.failure_class is FailureClass.INVALID_OUTPUT and exc.message
        assert y.shape != (4,) or not np.isfinite(y).all()
        return
    assert out.shape == (4,) and np.isfinite(out).all()
    np.testing.assert_array_equal(out, y)


@pytest.mark.parametrize("y", [None, "1,2,3,4", [1, 2, 3], {"CD": 1}, ["a"] * 4])
def test_checked_output_refuses_non_numbers_and_shapes(y: object) -> None:
    with pytest.raises(AdapterFailure) as info:
        checked_output(y)
    assert info.value.failure_class is FailureClass.INVALID_OUTPUT


@pytest.mark.zenoh
@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_dispatcher_rejects_non_finite_y_of_a_leased_job(target: Target, bad: str) -> None:
    """A worker that bypasses checked_output: its result is rejected, the job stays open."""
    target.dispatcher.submit(f"nf-{bad}", [1.0] * 6)
    worker = f"nf-worker-{abs(hash(bad))}"
    token = target.client.liveliness().declare_token(KEYS.worker(worker))  # registered
    job = None
    while job is None or job.job_id != f"nf-{bad}":  # earlier jobs of the module may be queued
        ok, _ = ask(target, KEYS.jobs, JobRequest(worker_id=worker).encode())
        job = decode_job_reply(ok[0])
        assert hasattr(job, "job_id"), "the job was not handed out"
    token.undeclare()  # results need no token: the lease is what is checked
    result = Result(
        job_id=job.job_id, lease_id=job.lease_id, worker_id=worker, attempt=job.attempt,
        z=job.z, y=(1.0, 2.0, 3.0, 4.0), wall_s=0.0,
    )  # fmt: skip
    forged = result.encode().replace(b'"y":[1.0', f'"y":[{bad}'.encode(), 1)
    ok, _ = ask(target, KEYS.results, forged)
    ack = decode(Ack, ok[0])
    assert ack.status == "rejected" and "y" in ack.reason
    assert all(r.job_id != job.job_id for r in target.recorded), "reached the store / GP"
    ok, _ = ask(target, KEYS.results, result.encode())  # the honest result is still taken
    assert decode(Ack, ok[0]).status == "accepted"
    (recorded,) = [r for r in target.recorded if r.job_id == job.job_id]
    assert recorded.y is not None and all(math.isfinite(v) for v in recorded.y)
