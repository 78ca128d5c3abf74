"""The external-command adapter against a fake solver: every outcome lands in its class."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from altraj.worker.adapters.base import Adapter, AdapterFailure, FailureClass
from altraj.worker.adapters.command import CommandAdapter
from altraj.worker.adapters.options import AdapterConfigError
from altraj.worker.adapters.process import group_alive
from altraj.worker.adapters.registry import load_adapter

SOLVER = Path(__file__).parent / "fake_solvers" / "solver.py"
Z = np.array([25_000.0, 6.5, 3.0, -2.0, 0.02, 80.0])
Y = np.array([0.065, 0.3, -0.002, 2.0])


def options(tmp_path: Path, mode: str, **extra: Any) -> dict[str, Any]:
    """Options running the fake solver in ``mode``, results read from results.json."""
    return {
        "command": [sys.executable, str(SOLVER), mode, "params.in"],
        "parameters_file": "params.in",
        "workdir_root": str(tmp_path / "runs"),
        "output": {"format": "json", "file": "results.json"},
        "kill_grace_s": 0.5,
    } | extra


def adapter(tmp_path: Path, mode: str, **extra: Any) -> CommandAdapter:
    a = load_adapter("command", options(tmp_path, mode, **extra))
    assert isinstance(a, CommandAdapter)
    return a


def failure(a: CommandAdapter, job_id: str = "j1") -> AdapterFailure:
    with pytest.raises(AdapterFailure) as info:
        a.evaluate(Z, job_id=job_id, attempt=1)
    return info.value


def pid_alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


# -- success ---------------------------------------------------------------------------


def test_json_success_cleans_up_its_work_directory(tmp_path: Path) -> None:
    a = adapter(tmp_path, "ok-json")
    assert isinstance(a, Adapter)
    np.testing.assert_allclose(a.evaluate(Z, job_id="j1", attempt=1), Y)
    assert not (tmp_path / "runs" / "j1-a1").exists()


def test_keyvalue_in_dakota_order(tmp_path: Path) -> None:
    a = adapter(tmp_path, "ok-keyvalue", output={"format": "keyvalue", "file": "results.txt"})
    np.testing.assert_allclose(a.evaluate(Z, job_id="j1", attempt=1), Y)


def test_regex_over_stdout(tmp_path: Path) -> None:
    pattern = r"CD=(?P<CD>\S+) CL=(?P<CL>\S+) Cm=(?P<Cm>\S+) mdot_air=(?P<mdot_air>\S+)"
    a = adapter(tmp_path, "ok-stdout", output={"format": "regex", "pattern": pattern})
    np.testing.assert_allclose(a.evaluate(Z, job_id="j1", attempt=1), Y)


def test_work_directory_layout_and_templates(tmp_path: Path) -> None:
    case = tmp_path / "case"
    (case / "system").mkdir(parents=True)
    (case / "system" / "static").write_text("copied $verbatim\n")
    template = tmp_path / "inputs.template"
    template.write_text("M $mach alpha ${alpha} job $job_id try $attempt in $workdir cost $$5\n")
    a = adapter(
        tmp_path,
        "ok-json",
        case_dir="case",
        base_dir=str(tmp_path),
        templates=[{"source": "inputs.template"}, {"source": template, "target": "sub/in.txt"}],
        keep_successful=True,
        env={"JOB_TAG": "$job_id"},
    )
    a.evaluate(Z, job_id="job/7", attempt=2)
    workdir = tmp_path / "runs" / "job_7-a2"
    assert (workdir / "system" / "static").read_text() == "copied $verbatim\n"
    rendered = f"M 6.5 alpha 3.0 job job/7 try 2 in {workdir} cost $5\n"
    assert (workdir / "inputs").read_text() == rendered
    assert (workdir / "sub" / "in.txt").read_text() == rendered
    params = (workdir / "params.in").read_text().split()
    assert params[:2] == ["6", "variables"] and params[-2:] == ["job/7", "eval_id"]
    assert float(params[params.index("mach") - 1]) == 6.5
    assert {"stdout.log", "stderr.log", "results.json"} <= {p.name for p in workdir.iterdir()}


def test_shell_command(tmp_path: Path) -> None:
    command = f"{sys.executable} {SOLVER} ok-json params.in && test -f results.json"
    a = adapter(tmp_path, "ok-json", command=command, shell=True)
    np.testing.assert_allclose(a.evaluate(Z, job_id="j1", attempt=1), Y)


def test_stray_children_are_killed_after_a_normal_exit(tmp_path: Path) -> None:
    a = adapter(tmp_path, "stray", keep_successful=True)
    np.testing.assert_allclose(a.evaluate(Z, job_id="j1", attempt=1), Y)
    pids = [int(p) for p in (tmp_path / "runs" / "j1-a1" / "pids.txt").read_text().split()]
    assert not any(pid_alive(pid) for pid in pids)


# -- failures --------------------------------------------------------------------------


def test_nonzero_exit_is_permanent_with_log_tail_and_kept_directory(tmp_path: Path) -> None:
    exc = failure(adapter(tmp_path, "exit-3"))
    assert exc.failure_class is FailureClass.PERMANENT
    assert "exit status 3" in exc.message
    assert "diverged" in exc.log_tail and "mode exit-3" in exc.log_tail
    assert (tmp_path / "runs" / "j1-a1" / "stderr.log").is_file()


def test_listed_exit_code_is_transient(tmp_path: Path) -> None:
    exc = failure(adapter(tmp_path, "exit-3", transient_exit_codes=[3]))
    assert exc.failure_class is FailureClass.TRANSIENT


def test_timeout_kills_the_whole_process_group(tmp_path: Path) -> None:
    a = adapter(tmp_path, "hang", timeout_s=1.0)
    start = time.monotonic()
    exc = failure(a)
    elapsed = time.monotonic() - start
    assert exc.failure_class is FailureClass.TRANSIENT
    assert "timed out after 1 s" in exc.message
    pids = [int(p) for p in (tmp_path / "runs" / "j1-a1" / "pids.txt").read_text().split()]
    assert len(pids) == 2  # the solver and its SIGTERM-ignoring child
    assert not any(pid_alive(pid) for pid in pids)
    assert not group_alive(pids[0])
    assert elapsed < 1.0 + 2 * 0.5 + 2.0  # timeout, SIGTERM grace, SIGKILL, slack


@pytest.mark.parametrize(
    ("mode", "needle"),
    [
        ("garbage", "not valid JSON"),
        ("nan", "non-finite output: CL"),
        ("nothing", "results.json was not written"),
        ("truncated", "not valid JSON"),
        ("partial", "missing Cm"),
    ],
)
def test_unusable_output_is_invalid(tmp_path: Path, mode: str, needle: str) -> None:
    exc = failure(adapter(tmp_path, mode))
    assert exc.failure_class is FailureClass.INVALID_OUTPUT
    assert needle in exc.message
    assert f"mode {mode}" in exc.log_tail


def test_fail_marker_is_permanent_by_default(tmp_path: Path) -> None:
    exc = failure(adapter(tmp_path, "fail-marker"))
    assert exc.failure_class is FailureClass.PERMANENT
    assert "shock detached" in exc.message


def test_fail_marker_class_is_configurable(tmp_path: Path) -> None:
    exc = failure(adapter(tmp_path, "fail-marker", fail_class="transient"))
    assert exc.failure_class is FailureClass.TRANSIENT


def test_dakota_fail_in_results_file(tmp_path: Path) -> None:
    output = {"format": "keyvalue", "file": "results.txt"}
    exc = failure(adapter(tmp_path, "dakota-fail", output=output))
    assert exc.failure_class is FailureClass.PERMANENT
    assert "FAIL" in exc.message


def test_command_that_cannot_start_is_transient(tmp_path: Path) -> None:
    exc = failure(adapter(tmp_path, "ok-json", command=["./no-such-solver"]))
    assert exc.failure_class is FailureClass.TRANSIENT
    assert "cannot start" in exc.message


def test_retry_gets_its_own_directory(tmp_path: Path) -> None:
    a = adapter(tmp_path, "exit-3")
    for attempt in (1, 2):
        with pytest.raises(AdapterFailure):
            a.evaluate(Z, job_id="j1", attempt=attempt)
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["j1-a1", "j1-a2"]


# -- configuration ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"output": None}, "output: Field required"),
        ({"output": {"format": "json"}}, "output: format 'json' needs a file"),
        ({"output": {"format": "regex", "pattern": "(?P<CX>.*)"}}, "output: named groups"),
        ({"output": {"format": "regex", "pattern": "("}}, "not a valid regular expression"),
        ({"output": {"format": "xml", "file": "r"}}, "output.format: Input should be"),
        ({"timeout_s": -1}, "timeout_s: Input should be greater than 0"),
        ({"fail_class": "sometimes"}, "fail_class: Input should be"),
        ({"shell": True}, "command: must be one string when shell = true"),
        ({"command": ["no-such-program-xyz"]}, "command.0: 'no-such-program-xyz' is not on PATH"),
        ({"command": ["echo", "$Mach"]}, "command.1: unknown placeholder $Mach"),
        ({"env": {"X": "$"}}, "env.X: malformed $ placeholder"),
        ({"case_dir": "nowhere"}, "case_dir: "),
        ({"templates": [{"source": "missing.in"}]}, "templates.0.source: "),
        ({"colour": "red"}, "colour: Extra inputs are not permitted"),
    ],
)
def test_bad_configuration_is_one_line_naming_the_field(
    tmp_path: Path, change: dict[str, Any], needle: str
) -> None:
    opts = {k: v for k, v in (options(tmp_path, "ok-json") | change).items() if v is not None}
    with pytest.raises(AdapterConfigError) as info:
        load_adapter("command", opts)
    message = str(info.value)
    assert message.startswith("adapter 'command': ")
    assert needle in message
    assert "\n" not in message


def test_unknown_template_placeholder_is_a_config_error(tmp_path: Path) -> None:
    (tmp_path / "bad.template").write_text("Mach $mach, altitude $altitude\n")
    opts = options(
        tmp_path, "ok-json", base_dir=str(tmp_path), templates=[{"source": "bad.template"}]
    )
    with pytest.raises(AdapterConfigError, match=r"templates\.0\.source: .*\$altitude"):
        load_adapter("command", opts)
