"""The monitor's view (formatting only; the live monitor runs in the Zenoh tests)."""

from __future__ import annotations

import time

from altraj.common.messages import DispatcherStatus, Progress, Status
from altraj.orchestrator.monitor import WIDTH, View, describe_event


def _progress(event: str, seq: int = 0, t: float | None = None, **data) -> Progress:
    return Progress(study="s", seq=seq, time=t or time.time(), event=event, data=data)


def _status(revoked: int = 0, **study) -> Status:
    dispatcher = DispatcherStatus(
        revoked=revoked,
        queued=0,
        running=2,
        done=30,
        failed=0,
        requeued=0,
        rejected=0,
        duplicates=0,
        paused=False,
        workers=[],
    )
    return Status(study="s", time=time.time(), dispatcher=dispatcher, study_status=study)


def _iteration(calls: int, **over):
    data = {
        "iteration": 9,
        "calls": calls,
        "budget": 250,
        "change": 1.8e-4,
        "max_std": [5.5e-05, 2.5e-05, 6.6e-06, 0.088],
        "stop_rule": "stagnation",
        "tolerance": 1e-4,
        "below": 0,
        "patience": 5,
        "predicted_stop": 52,
    }
    return _progress("iteration", **{**data, **over})


def test_view_labels_the_std_and_gives_both_etas():
    view = View("s")
    view.on_status(_status(state="running", calls_budget=250, mode="sync", strategy="gp"))
    now = time.time()
    for k in range(11):  # 10 calls in 60 s: 10 calls/min
        view.on_progress(_progress("job", seq=k, t=now - 60 + 6 * k, job_id=f"j{k}", state="done"))
    view.on_progress(_iteration(42))
    lines = view.lines()
    text = "\n".join(lines)
    assert all(len(line) <= WIDTH for line in lines)
    assert "CD 5.5e-05  CL 2.5e-05  Cm 6.6e-06  mdot 0.088 kg/s" in text
    assert "change 1.8e-04 (tolerance 1e-04, 0 of 5 below)" in text
    assert "ETA predicted stop (52 calls) 1.0 min" in text  # 10 calls at 10 calls/min
    assert "ETA budget (250 calls) 21 min" in text
    assert "exact calls 42 of 250" in text


def test_final_frame_shows_the_finished_study():
    view = View("s")
    view.on_status(_status(state="running", calls_budget=250))
    view.on_progress(_iteration(45))
    view.on_progress(_progress("job_finished", calls=49, job_id="it0013-00"))
    message = "trajectory stagnated: change 1.27e-05 below tolerance 0.0001 for 5 iterations"
    err = {"alt_mean_pct": 3.59e-4, "mach_mean_pct": 3.81e-4}
    view.on_progress(
        _progress("stopped", calls=49, reason="stagnation", message=message, error_vs_reference=err)
    )
    view.on_progress(_progress("finished", reason="stagnation"))
    text = "\n".join(view.lines())
    assert "finished (stagnation)" in text and "exact calls 49 of 250" in text
    assert f"result   {message}" in text
    assert "altitude 3.59e-04 %, Mach 3.81e-04 %" in text
    assert "running" not in text.splitlines()[0] and "ETA" not in text


def test_events_read_as_one_short_line():
    long = "x" * 500
    for event in (
        _progress("job", job_id="doe-01", state="requeued", worker_id="w1", attempt=2, reason=long),
        _progress("job_failed", job_id="doe-02", failure_class="permanent", calls=3, message=long),
        _progress("worker", worker_id="w1", state="gone"),
        _progress("something_new", a=1, b=[1, 2, 3], c=long),
    ):
        line = describe_event(event)
        assert len(line) <= WIDTH - 9 and "{" not in line
    assert "job doe-01 requeued on w1 (attempt 2): xxx" in describe_event(
        _progress("job", job_id="doe-01", state="requeued", worker_id="w1", attempt=2, reason="xxx")
    )


def test_view_shows_revoked_leases_only_when_there_are_some():
    """A re-issued copy cancelled when its original result landed counts as revoked."""
    quiet, busy = View("s"), View("s")
    quiet.on_status(_status(state="running"))
    busy.on_status(_status(revoked=3, state="running"))
    assert "revoked" not in "\n".join(quiet.lines())
    jobs = next(line for line in busy.lines() if line.startswith("jobs"))
    assert "revoked 3" in jobs and len(jobs) <= WIDTH
