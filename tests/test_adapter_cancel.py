"""Cancelling a running evaluation from another thread (a revoked lease, issue 13):
the command adapter kills the solver's whole process group and deletes the work
directory, the isolated wrapper kills its child; both raise JobCancelled; a cancel of
another job is ignored, one that comes just before the job starts is kept for it."""

from __future__ import annotations

import os
import sys
import textwrap
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from test_adapter_command import SOLVER, Z, pid_alive

from altraj.worker.adapters.base import JobCancelled
from altraj.worker.adapters.cancel import CancelSwitch
from altraj.worker.adapters.process import group_alive
from altraj.worker.adapters.registry import load_adapter
from altraj.worker.models.representative import evaluate_point


def wait_until(predicate: Callable[[], bool], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def in_thread(target: Callable[[], None]) -> threading.Thread:
    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread


def test_a_switch_cancels_only_its_job_and_keeps_an_early_cancel() -> None:
    switch = CancelSwitch()
    with switch.running("j1") as event:
        switch.cancel("j2")
        assert not event.is_set()
        switch.cancel("j1")
        assert event.is_set()
    switch.cancel("j3")  # before j3 starts
    with switch.running("j3") as event:
        assert event.is_set()
    with switch.running("j4") as event:
        assert not event.is_set()


def test_cancel_kills_the_solver_group_and_deletes_the_work_directory(tmp_path: Path) -> None:
    options = {
        "command": [sys.executable, str(SOLVER), "hang", "params.in"],
        "parameters_file": "params.in",
        "workdir_root": str(tmp_path / "runs"),
        "output": {"format": "json", "file": "results.json"},
        "kill_grace_s": 0.5,
        "keep_successful": True,  # a cancelled run's directory goes all the same
    }
    adapter = load_adapter("command", options)
    pids_file = tmp_path / "runs" / "j1-a1" / "pids.txt"
    pids: list[int] = []

    def cancel_once_running() -> None:
        wait_until(lambda: pids_file.exists() and len(pids_file.read_text().split()) == 2)
        pids.extend(int(p) for p in pids_file.read_text().split())
        adapter.cancel("j0")  # another job's cancel: ignored
        time.sleep(0.3)
        assert all(pid_alive(p) for p in pids)
        adapter.cancel("j1")

    thread = in_thread(cancel_once_running)
    with pytest.raises(JobCancelled, match="group was killed"):
        adapter.evaluate(Z, job_id="j1", attempt=1)
    thread.join()
    assert len(pids) == 2  # the solver and its SIGTERM-ignoring child
    assert not any(pid_alive(p) for p in pids) and not group_alive(pids[0])
    assert not (tmp_path / "runs" / "j1-a1").exists()


def test_cancel_kills_an_isolated_child_and_the_next_job_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "slowmod.py").write_text(
        textwrap.dedent(
            """
            import os, time
            from altraj.worker.models.representative import evaluate_point

            def model(z, pid_file, slow_marker):
                with open(pid_file, "w") as f:
                    f.write(str(os.getpid()))
                if os.path.exists(slow_marker):
                    time.sleep(60)
                return evaluate_point(z)
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    pid_file, slow = tmp_path / "pid", tmp_path / "slow"
    slow.touch()
    options = {"pid_file": str(pid_file), "slow_marker": str(slow)}
    adapter = load_adapter(
        "python", {"target": "slowmod:model", "timeout_s": 120.0, "options": options}
    )
    try:

        def cancel_once_running() -> None:
            wait_until(lambda: pid_file.exists() and pid_file.read_text() != "")
            adapter.cancel("j1")

        thread = in_thread(cancel_once_running)
        with pytest.raises(JobCancelled):
            adapter.evaluate(Z, job_id="j1", attempt=1)
        thread.join()
        child = int(pid_file.read_text())
        assert child != os.getpid() and not pid_alive(child)
        slow.unlink()
        y = adapter.evaluate(Z, job_id="j2", attempt=1)  # in a fresh child
        np.testing.assert_array_equal(y, evaluate_point(Z))
        assert int(pid_file.read_text()) not in (child, os.getpid())
    finally:
        adapter.close()
