"""The adapter contract of issue 16: factories get only the context they declare, a
bad option is one line, identities, killable Python calls, diagnostics, restartable
command runs with ``$previous_dir`` and ``$cores``, the kept-directory cleanup, and
``altraj adapter check`` on the built-in model, a command adapter and a plugin."""

from __future__ import annotations

import json
import os
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from test_adapter_plugins import installed_plugin  # noqa: F401  (a fixture)

from altraj.orchestrator import cli
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.report.jobs import job_rows
from altraj.orchestrator.store import StudyStore, load_study
from altraj.orchestrator.study import Study, new_record
from altraj.worker.adapters.base import AdapterFailure, FailureClass, Outputs, split_output
from altraj.worker.adapters.casefiles import prune_workdirs
from altraj.worker.adapters.options import AdapterConfigError
from altraj.worker.adapters.registry import adapter_identity, call_factory, load_adapter
from altraj.worker.adapters.spec import AdapterSpec
from altraj.worker.models.representative import evaluate_point
from altraj.worker.service import build_adapter

FAKE_SOLVER = Path(__file__).parent / "fake_solvers" / "solver.py"


class _Named:
    """The least an adapter is: an object with evaluate(z, job_id=, attempt=)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def evaluate(self, z, *, job_id, attempt):
        return np.zeros(4)


def test_a_factory_gets_only_the_context_it_declares():
    seen = {}

    def plain(options):
        seen["plain"] = options
        return _Named("a")

    def wants_base(options, *, base_dir):
        seen["base"] = base_dir
        return _Named("b")

    def wants_all(options, **context):
        seen["all"] = context
        return _Named("c")

    context = {"base_dir": Path("/x"), "cores": 4, "worker_id": "w"}
    assert call_factory("p", plain, {"scale": 2.0}, context).name == "a"
    assert seen["plain"] == {"scale": 2.0}
    assert call_factory("p", wants_base, {}, context).name == "b" and seen["base"] == Path("/x")
    assert call_factory("p", wants_all, {}, context).name == "c" and seen["all"] == context


def test_a_callable_that_is_no_factory_is_one_line():
    """os:getcwd takes no options; a factory returning no adapter is named as such."""
    import os

    for factory in (os.getcwd, lambda options: "not an adapter"):
        with pytest.raises(AdapterConfigError) as err:
            call_factory("x", factory, {}, {"base_dir": Path(".")})
        assert "is not an adapter factory" in str(err.value) and "\n" not in str(err.value)


def test_the_test_plugin_gets_its_option_and_a_bad_one_is_one_line(installed_plugin):  # noqa: F811
    adapter = AdapterSpec("constant", {"scale": 2.0}, Path("/somewhere")).build(cores=2)
    np.testing.assert_allclose(adapter.evaluate(np.zeros(6), job_id="j", attempt=1)[0], 0.2)
    with pytest.raises(AdapterConfigError) as err:
        load_adapter("constant", {"scael": 2.0}, base_dir=Path("."))
    message = str(err.value)
    assert "\n" not in message and "'scael'" in message and message.startswith("adapter 'constant'")


def test_identity_names_the_adapter_its_version_and_its_options(installed_plugin):  # noqa: F811
    name, version, digest = adapter_identity("constant", {"scale": 2.0}).split()
    assert (name, version) == ("constant", "0.1.0") and len(digest) == 12
    assert adapter_identity("constant", {"scale": 2.0}) != adapter_identity("constant", {})
    assert adapter_identity("representative").split()[:2] == ["representative", "0.1.0"]


@pytest.fixture
def module_dir(tmp_path, monkeypatch):
    (tmp_path / "hangmod.py").write_text(
        textwrap.dedent(
            """
            import os, time
            from pathlib import Path
            from altraj.worker.models.representative import evaluate_point

            def model(z, marker="", pid_file=""):
                if pid_file:
                    Path(pid_file).write_text(str(os.getpid()))
                if marker and not Path(marker).exists():
                    Path(marker).write_text("hung once")
                    time.sleep(60)
                return evaluate_point(z)

            def crash(z):
                os._exit(9)
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_a_hanging_python_callable_ends_at_its_timeout_then_the_retry_succeeds(module_dir):
    options = {
        "target": "hangmod:model",
        "timeout_s": 1.0,
        "kill_grace_s": 0.5,
        "options": {"marker": str(module_dir / "hung"), "pid_file": str(module_dir / "pid")},
    }
    adapter = load_adapter("python", options, base_dir=module_dir)
    z = np.array([25000.0, 6.0, 3.0, 0.0, 0.02, 500.0])
    try:
        start = time.perf_counter()
        with pytest.raises(AdapterFailure) as err:
            adapter.evaluate(z, job_id="j1", attempt=1)
        assert 1.0 <= time.perf_counter() - start < 4.0
        assert err.value.failure_class is FailureClass.TRANSIENT
        assert "timed out after 1 s" in err.value.message
        hung_pid = int((module_dir / "pid").read_text())
        with pytest.raises(ProcessLookupError):
            os.kill(hung_pid, 0)  # the hung child is gone
        y = adapter.evaluate(z, job_id="j1", attempt=2)
        np.testing.assert_array_equal(y, evaluate_point(z))
        assert int((module_dir / "pid").read_text()) != os.getpid()  # it ran in a child
    finally:
        adapter.close()


def test_a_dying_python_child_is_a_permanent_failure(module_dir):
    adapter = load_adapter("python", {"target": "hangmod:crash", "timeout_s": 5.0})
    try:
        with pytest.raises(AdapterFailure) as err:
            adapter.evaluate(np.zeros(6), job_id="j", attempt=1)
        assert err.value.failure_class is FailureClass.PERMANENT
        assert "exit code 9" in err.value.message
    finally:
        adapter.close()


def test_job_timeout_wraps_the_builtin_model_in_a_child():
    adapter = build_adapter(AdapterSpec("representative", {"cost_s": 3.0}), job_timeout_s=0.5)
    try:
        with pytest.raises(AdapterFailure, match=r"timed out after 0\.5 s"):
            adapter.evaluate(np.array([25000.0, 6.0, 3.0, 0.0, 0.02, 500.0]), job_id="j", attempt=1)
    finally:
        adapter.close()


def command_options(tmp_path, script, **extra):
    (tmp_path / "run.py").write_text(textwrap.dedent(script))
    return {
        "command": [
            sys.executable,
            str(tmp_path / "run.py"),
            "$previous_dir",
            "$cores",
            "$attempt",
        ],
        "output": {"format": "json", "file": "results.json"},
        "workdir_root": str(tmp_path / "runs"),
        **extra,
    }


RESTARTING = """
    import json, sys
    from pathlib import Path
    previous, cores, attempt = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    if attempt == 1:
        Path("checkpoint").write_text("iteration 500")
        sys.exit(75)  # "try again"
    restart = (Path(previous) / "checkpoint").read_text() if previous else "none"
    Path("results.json").write_text(json.dumps(
        {"CD": 0.02, "CL": 0.1, "Cm": 0.0, "mdot_air": 10.0,
         "restart_from": restart, "cores": cores, "residual": 1e-7}))
"""


def test_a_retry_sees_the_previous_attempts_directory_and_its_cores(tmp_path):
    options = command_options(tmp_path, RESTARTING, transient_exit_codes=[75])
    adapter = load_adapter("command", options, base_dir=tmp_path, cores=4)
    with pytest.raises(AdapterFailure) as err:
        adapter.evaluate(np.zeros(6), job_id="j7", attempt=1)
    assert err.value.failure_class is FailureClass.TRANSIENT
    y = adapter.evaluate(np.zeros(6), job_id="j7", attempt=2)
    assert y.diagnostics == {"restart_from": "iteration 500", "cores": 4, "residual": 1e-7}


def test_diagnostics_reach_the_store_and_the_progress_events(tmp_path):
    options = command_options(tmp_path, RESTARTING, transient_exit_codes=[75])
    adapter = load_adapter("command", options, base_dir=tmp_path)
    from altraj.orchestrator.config import parse_config

    cfg = parse_config(
        {
            "integrator": {"t_final_s": 10.0},
            "infill": {"initial_points": 4},
            "stop": {"budget": 4},
            "plausibility": {"outlier_policy": "accept"},
        }
    )
    store = StudyStore.create(tmp_path / "s.h5", new_record(cfg))
    events = []
    evaluator = LocalEvaluator(adapter, max_attempts=2, adapter="command x y")
    Study(cfg, evaluator, store=store, on_progress=events.append, adapter="command x y").run()
    store.close()
    rows = load_study(tmp_path / "s.h5").doe
    assert len(rows) == 4 and all(r.attempt == 2 for r in rows)
    assert all(r.diagnostics["restart_from"] == "iteration 500" for r in rows)
    assert all(r.adapter == "command x y" for r in rows)
    rows_of_report = dict(job_rows(load_study(tmp_path / "s.h5")))
    assert rows_of_report["diagnostic residual"] == "1e-07 to 1e-07 over 4 jobs"
    assert rows_of_report["adapters"] == "command x y: 4 jobs"
    finished = [e for e in events if e["event"] == "job_finished"]
    assert finished and finished[0]["diagnostics"]["residual"] == 1e-7


def test_diagnostics_assigned_after_building_the_outputs_are_cleaned_too():
    out = Outputs(np.ones(4), {"cells": 10})
    out.diagnostics = {"residual": float("nan"), "history": [1, 2], "cells": 10}
    y, diagnostics = split_output(out)
    assert np.array_equal(y, np.ones(4))
    assert diagnostics == {"residual": "nan", "history": "[1, 2]", "cells": 10}
    json.dumps(diagnostics, allow_nan=False)  # what the worker's result writer requires


def test_kept_directories_are_pruned_by_age_then_size(tmp_path):
    root = tmp_path / "runs"
    for i, (age_h, size) in enumerate([(50, 10), (5, 3000), (4, 3000), (1, 3000)]):
        d = root / f"j{i}-a1"
        d.mkdir(parents=True)
        (d / "data").write_bytes(b"x" * size)
        t = time.time() - 3600 * age_h
        os.utime(d, (t, t))
    current = root / "j9-a1"
    current.mkdir()
    deleted = prune_workdirs(root, keep=current, max_age_s=24 * 3600, max_bytes=6500)
    assert [p.name for p in deleted] == ["j0-a1", "j1-a1"]  # too old, then the oldest
    assert sorted(p.name for p in root.iterdir()) == ["j2-a1", "j3-a1", "j9-a1"]


def check(argv, capsys):
    code = cli.main(["adapter", "check", *argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_adapter_check_on_the_builtin_model(capsys):
    code, out = check([], capsys)
    assert code == 0 and out["ok"] and out["plausible"]
    assert out["z"]["h"] == 22000.0 and out["adapter"].startswith("representative 0.1.0 ")
    z = list(out["z"].values())
    np.testing.assert_allclose(list(out["y"].values()), evaluate_point(np.array(z)))
    code, out = check(["--point", "50000,6,3,0,0.02,500"], capsys)  # out of the domain
    assert (
        code == 1
        and out["failure_class"] == "permanent"
        and "h = 50000 m is outside" in out["message"]
    )


def test_adapter_check_on_a_command_adapter(tmp_path, capsys):
    toml = tmp_path / "cmd.toml"
    toml.write_text(
        "[adapter]\n"
        f'command = ["{sys.executable}", "{FAKE_SOLVER}", "ok-json", "params.in"]\n'
        'parameters_file = "params.in"\n'
        'output = { format = "json", file = "results.json" }\n'
        'workdir_root = "runs"\nkeep_successful = true\n'
    )
    code, out = check(
        ["--adapter", "command", "--adapter-config", str(toml), "--point", "25000,6,3,1,0.02,500"],
        capsys,
    )
    assert code == 0 and out["y"] == {
        "CD": 0.06,
        "CL": 0.30000000000000004,
        "Cm": 0.001,
        "mdot_air": 2.0,
    }
    assert out["job_dir"] == str(tmp_path / "runs" / "check-a1")
    assert (tmp_path / "runs" / "check-a1" / "results.json").is_file()
    toml.write_text(toml.read_text().replace("ok-json", "exit-3"))
    code, out = check(["--adapter", "command", "--adapter-config", str(toml)], capsys)
    assert code == 1 and out["failure_class"] == "permanent"
    assert "exit status 3" in out["message"] and "diverged" in out["log_tail"]


def test_adapter_check_on_a_plugin(installed_plugin, tmp_path, capsys):  # noqa: F811
    toml = tmp_path / "plugin.toml"
    toml.write_text("[adapter]\nscale = 2.0\n")
    code, out = check(["--adapter", "constant", "--adapter-config", str(toml)], capsys)
    assert code == 0 and out["y"] == {"CD": 0.2, "CL": 0.4, "Cm": 0.6, "mdot_air": 8.0}
    toml.write_text("[adapter]\nscael = 2.0\n")
    assert (
        cli.main(["adapter", "check", "--adapter", "constant", "--adapter-config", str(toml)]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'scael'" in err and "Traceback" not in err


def test_adapter_check_flags_a_finite_garbage_output(tmp_path, capsys):
    toml = tmp_path / "cmd.toml"
    toml.write_text(
        "[adapter]\n"
        f'command = ["{sys.executable}", "{FAKE_SOLVER}", "huge-cd", "params.in"]\n'
        'parameters_file = "params.in"\n'
        'output = { format = "json", file = "results.json" }\n'
        'workdir_root = "runs"\n'
    )
    code, out = check(["--adapter", "command", "--adapter-config", str(toml)], capsys)
    assert code == 1 and out["ok"] and not out["plausible"]
    assert out["message"].startswith("implausible: CD = 1e+30 outside [-5, 5]")
    assert out["diagnostics"] == {"residual": 3e-5}


def test_the_studys_vehicle_reaches_a_model_running_in_a_child():
    from altraj.common.vehicle import VEHICLE
    from altraj.worker.models.representative import RepresentativeModel

    other = VEHICLE.configurable() | {
        "dry_cg_x_fraction": VEHICLE.configurable()["dry_cg_x_fraction"] * 1.05
    }
    z = np.array([25000.0, 6.0, 3.0, 0.0, 0.02, 500.0])
    adapter = build_adapter(AdapterSpec("representative"), job_timeout_s=30.0)
    try:
        adapter.use_vehicle(other)
        y = adapter.evaluate(z, job_id="j", attempt=1)
    finally:
        adapter.close()
    expected = RepresentativeModel(VEHICLE.with_overrides(other)).evaluate_point(z)
    np.testing.assert_array_equal(y, expected)
    assert not np.array_equal(y, evaluate_point(z))
