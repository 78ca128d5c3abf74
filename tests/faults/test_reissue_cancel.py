"""A re-issued copy of a job is cancelled when the original result lands (issue 13).

Real processes: an orchestrator, three ``altraj worker --adapter command`` processes
running the fake solver's ``slow`` mode (tests/fake_solvers/solver.py), which logs
``start PID TAG`` and, only when it completes, ``done PID TAG``. Worker A is frozen
(SIGSTOP) in the middle of its job until the orchestrator gives that job up
(``--reconnect-grace 1``) and re-issues it to worker B, a slow node; then A is thawed:
its solver finished meanwhile, its original result lands and is accepted. B's copy
must then be killed at once (its solver pid gone, no ``done`` line ever), by the
pushed cancel or, when that put is lost (B's link was down), by B's lease check.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import pytest
from fault_cluster import FaultCluster
from zenoh_cluster import wait_for

from altraj.common.processes import proc_stat, python_command

pytestmark = pytest.mark.zenoh

SOLVER = Path(__file__).resolve().parents[1] / "fake_solvers" / "solver.py"
FAST_S = 4.0  # the solver's run on workers A and C [s]
SLOW_S = 20.0  # on worker B: its copy would complete this long after it started [s]
KILLED_WITHIN_S = 5.0  # from the original result's journaling to the copy's death


def solver_config(path: Path, tag: str, sleep_s: float, log: Path) -> Path:
    """A command-adapter TOML running the fake solver's ``slow`` mode."""
    env = {"FAKE_SOLVER_LOG": str(log), "FAKE_SOLVER_SLEEP_S": repr(sleep_s)}
    env["FAKE_SOLVER_TAG"] = f"{tag} $job_id $attempt"
    path.write_text(
        "[adapter]\n"
        f"command = {json.dumps([sys.executable, str(SOLVER), 'slow', 'params.in'])}\n"
        'parameters_file = "params.in"\n'
        f"workdir_root = {json.dumps(str(path.parent / f'runs-{tag}'))}\n"
        'output = { format = "json", file = "results.json" }\n'
        f"env = {{ {', '.join(f'{k} = {json.dumps(v)}' for k, v in env.items())} }}\n",
        encoding="utf-8",
    )
    return path


def solver_runs(log: Path) -> list[tuple[str, int, str, str, int]]:
    """(event, pid, worker tag, job id, attempt) of every line the solvers logged."""
    if not log.exists():
        return []
    out = []
    for line in log.read_text().splitlines():
        event, pid, tag, job_id, attempt = line.split()
        out.append((event, int(pid), tag, job_id, int(attempt)))
    return out


def pid_alive(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie."""
    try:
        state = proc_stat(pid)[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


@pytest.mark.parametrize("lost_put", [False, True], ids=["pushed", "put-lost"])
def test_reissued_copy_is_killed_when_the_original_result_lands(
    faults: FaultCluster, tmp_path: Path, lost_put: bool
) -> None:
    """The original result is accepted; the copy's solver dies within a few seconds,
    never completes, and the job is journaled finished once."""
    log = tmp_path / "solver.log"
    faults.configure(budget=3, mode="sync", initial_points=2)
    faults.start_study("--reconnect-grace", "1")
    workers = {}
    for tag, sleep_s in (("wA", FAST_S), ("wC", FAST_S)):
        cmd = worker_command(
            faults, tag, solver_config(tmp_path / f"{tag}.toml", tag, sleep_s, log)
        )
        workers[tag] = faults.start(cmd, tag)
    wait_for(lambda: faults.alive() and len(solver_runs(log)) == 2, 60, "both DoE jobs running")
    (job_id,) = [j for _, _, tag, j, _ in solver_runs(log) if tag == "wA"]
    workers["wA"].send_signal(signal.SIGSTOP)  # its solver (own process group) runs on
    try:
        # B checks its lease every second only when the put may be lost: else the push
        # alone must do it (a check would come after the copy's death is asserted)
        check_s = "1" if lost_put else "600"
        config_b = solver_config(tmp_path / "wB.toml", "wB", SLOW_S, log)
        workers["wB"] = faults.start(
            [*worker_command(faults, "wB", config_b), "--lease-check", check_s], "wB"
        )

        def copy() -> list[tuple[str, int, str, str, int]]:
            return [r for r in solver_runs(log) if r[2] == "wB" and r[3] == job_id]

        wait_for(lambda: faults.alive() and bool(copy()), 60, f"{job_id} re-issued to wB")
        _, copy_pid, _, _, copy_attempt = copy()[0]
        copy_started = time.monotonic()
        if lost_put:  # B's link goes down (the router drops it after 2 s): the put is lost
            workers["wB"].send_signal(signal.SIGSTOP)
            time.sleep(3.5)
    finally:
        workers["wA"].send_signal(signal.SIGCONT)
    wait_for(lambda: job_id in faults.finished_ids(), 30, f"{job_id} finished by wA's result")
    if lost_put:
        time.sleep(1.0)  # the cancel was put while B could not hear it
        workers["wB"].send_signal(signal.SIGCONT)
    wait_for(lambda: not pid_alive(copy_pid), KILLED_WITHIN_S + 3.0 * lost_put, "copy killed")
    assert copy_attempt >= 2 and time.monotonic() < copy_started + SLOW_S  # killed, not done
    assert ("done", copy_pid, "wB", job_id, copy_attempt) not in solver_runs(log)
    wait_for(lambda: not list((tmp_path / "runs-wB").glob("*")), 5, "the copy's dir deleted")
    wait_for(lambda: f"job {job_id} discarded" in faults.log("wB"), 5, "wB to drop the copy")
    assert f"job {job_id} cancelled by the orchestrator" in faults.log("wB")
    workers["wB"].kill()  # done with it: the study's last job is not left to the slow node
    summary = faults.finish()
    assert summary["exact_calls"] == 3
    assert faults.finished_ids().count(job_id) == 1
    assert f"duplicate result job={job_id}" not in faults.run_log()
    completed = [r for r in solver_runs(log) if r[0] == "done" and r[3] == job_id]
    assert [r[2] for r in completed] == ["wA"], "the job was computed to completion twice"


def worker_command(faults: FaultCluster, worker_id: str, config: Path) -> list[str]:
    """``altraj worker`` with the command adapter of ``config`` for the faults' study."""
    cmd = python_command("-m", "altraj.orchestrator.cli", "worker", "--study", faults.study)
    cmd += ["--connect", faults.endpoint, "--id", worker_id, "-v"]
    return [*cmd, "--adapter", "command", "--adapter-config", str(config)]
