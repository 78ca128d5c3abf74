"""Smoke tests of ``altraj bench model|decision|robustness|startup`` at minimal sizes.

They check that each benchmark runs end to end and writes valid output, not the
figures themselves (those are measured at full size, see docs/benchmarks.md).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from altraj.bench.robustness import Task, on_checkpoints, run_task
from altraj.orchestrator.cli import main
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.reference import cached_reference
from altraj.orchestrator.report.data import load_robustness


def _json_stdout(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_model_bench_json(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _json_stdout(capsys, ["bench", "model", "--repeats", "1", "--gp-size", "22", "--json"])
    ref = doc["reference"]
    assert ref["rhs_evaluations"] > 0 and ref["exact_calls"] >= ref["rhs_evaluations"]
    assert ref["steps"] > 1
    timings = {t["name"]: t["us"] for t in doc["timings_us"]}
    assert "exact call (evaluate_point)" in timings
    assert all(math.isfinite(us) and us > 0 for us in timings.values())


def test_decision_bench_json(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _json_stdout(
        capsys, ["bench", "decision", "--sizes", "12,24", "--repeats", "1", "--json"]
    )
    sizes = [t["n"] for t in doc["timings"]]
    assert sizes == [12, 24]
    for t in doc["timings"]:
        assert t["total_s"] == pytest.approx(sum(t["parts_s"].values()))
        assert t["steps"] > 1 and t["lml_evaluations"] > 0
        assert t["policy_total_s"] == pytest.approx(sum(t["policy_parts_s"].values()))


def test_decision_bench_above_the_cold_and_refit_limits(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "decision", "--sizes", "16,40", "--repeats", "1", "--json"]
    doc = _json_stdout(capsys, [*argv, "--cold-max", "20", "--refit-max", "20"])
    small, large = doc["timings"]
    assert small["cold_fit_s"] > 0 and small["refit_s"] > 0
    assert large["cold_fit_s"] is None and large["refit_s"] is None and large["total_s"] is None
    assert large["policy_total_s"] > 0 and large["update_s"] > 0


def test_checkpoints_show_only_computed_values() -> None:
    """Issue 14: before the first point and after the run stopped there is no value."""
    curve = [{"calls": 20, "e": 1.0}, {"calls": 24, "e": 0.5}, {"calls": 27, "e": 0.2}]
    values = on_checkpoints(curve, [10, 20, 25, 27, 40], "e")
    assert math.isnan(values[0]) and math.isnan(values[-1])
    assert values[1:4] == [1.0, 0.5, 0.2]
    # a run that went on to 40 calls without a new iteration holds its last value
    assert on_checkpoints(curve, [40], "e", last_calls=40) == [0.2]


def test_calls_to_accuracy_quartiles_count_unreached_as_beyond_the_budget() -> None:
    from altraj.bench.robustness import accuracy_quartiles

    runs = [
        {"calls_to_accuracy": {"0.1": c, "0.01": None, "0.001": None}} for c in (30, 40, 50, None)
    ]
    q = accuracy_quartiles(runs)
    assert q["0.1"]["reached"] == 3 and q["0.1"]["runs"] == 4
    assert q["0.1"]["median"] == 40 and q["0.1"]["q25"] == 30 and q["0.1"]["q75"] == 50
    assert q["0.01"] == {"reached": 0, "runs": 4, "median": None, "q25": None, "q75": None}


def test_run_task_curve_has_errors(tmp_path: Path) -> None:
    config = StudyConfig()
    reference = cached_reference(config, tmp_path)
    result = run_task(Task("gp", 0, 24, (20, 24)), config.model_dump_json(), reference)
    calls = [p["calls"] for p in result["curve"]]
    assert calls[0] == 20 and calls[-1] <= 24 and calls == sorted(calls)
    assert all(p["alt_pct"] >= 0 and p["mach_pct"] >= 0 for p in result["curve"])
    assert all(p["error_pct"] == max(p["alt_pct"], p["mach_pct"]) for p in result["curve"])
    assert set(result["calls_to_accuracy"]) == {"0.1", "0.01", "0.001"}


def test_robustness_bench_writes_valid_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["bench", "robustness", "--reps", "1", "--budget", "22", "--checkpoints", "20,22,75"]
    argv += ["--rtols", "1e-3,1e-5"]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path), "--plot"]) == 0
    printed = capsys.readouterr().out
    assert "exact calls at stop" in printed and "metric floor" in printed
    assert "cheapest direct RK45" in printed and "75 exact calls" not in printed
    assert (tmp_path / "robustness.png").stat().st_size > 0
    robustness = load_robustness(tmp_path / "robustness.json")  # the report's schema check
    assert list(robustness.strategies) == ["gp", "goal", "random", "none"]
    doc = json.loads((tmp_path / "robustness.json").read_text())
    assert doc["reference_exact_calls"] >= doc["reference_rhs_evaluations"] > 0
    assert doc["settings"]["checkpoints"] == [20, 22]  # nothing beyond the budget
    assert doc["metric_floor"]["error_pct"] > 0
    assert [r["rtol"] for r in doc["direct"]["rows"]] == [1e-3, 1e-4, 1e-5]
    assert set(doc["strategies"]["gp"]["calls_to_accuracy"]) == {"0.1", "0.01", "0.001"}
    assert doc["stagnation"]["n_runs"] == 1
    assert {r["strategy"] for r in doc["runs"]} == {"gp", "goal", "random", "none", "gp-stagnation"}
    with (tmp_path / "robustness.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows and set(rows[0]) == {
        "strategy",
        "seed",
        "calls",
        "alt_pct",
        "mach_pct",
        "error_pct",
    }


def test_tolerance_bench_reports_convergence(capsys):
    assert main(["bench", "tolerance", "--rtols", "1e-3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    loose, production = out["rows"]  # rtol 1e-3 and the production 1e-4
    assert loose["rtol"] == 1e-3 and production["factor"] == 1.0
    assert loose["exact_calls"] < production["exact_calls"] < out["reference"]["exact_calls"]
    assert production["error_pct"] == pytest.approx(out["metric_floor"]["error_pct"])
    assert loose["error_pct"] > production["error_pct"]
    # the reference's own error is well below the floor it is used to state
    assert out["reference"]["own_error"]["error_pct"] < 0.2 * out["metric_floor"]["error_pct"]
    assert out["cheapest_direct"]["0.1"] == loose["exact_calls"]


def test_engine_bench_reports_the_started_regime(capsys):
    assert main(["bench", "engine", "--scenario", "climb-cruise", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["started_everywhere"] is True
    assert out["reference"]["steps"] + 1 == len(out["rows"])
    lo, hi = out["ranges"]["t3_k"]
    assert 700.0 < lo < hi < 2300.0
    assert out["ranges"]["tt_ratio"][1] <= 1.0


def test_policies_bench_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "policies", "--scenarios", "example-ascent", "--policies", "refit,every_k"]
    doc = _json_stdout(capsys, [*argv, "--seeds", "0", "--budget", "26", "--json"])
    by_policy = {s["policy"]: s for s in doc["summary"]}
    assert set(by_policy) == {"refit", "every_k"}
    assert by_policy["refit"]["reoptimised"] == by_policy["refit"]["iterations"]
    assert by_policy["every_k"]["reoptimised"] < by_policy["every_k"]["iterations"]
    assert all(r["exact_calls"] <= 26 for r in doc["runs"])


def test_time_to_accuracy_is_when_the_error_stays_below_the_level() -> None:
    from altraj.bench.speedup import time_to_accuracy

    history = [(11.0, 1.0), (12.0, 0.05), (13.0, 0.2), (14.0, 0.05), (15.0, 0.005)]
    assert time_to_accuracy(history, 10.0) == {"0.1": 4.0, "0.01": 5.0}
    assert time_to_accuracy(history[:3], 10.0) == {"0.1": None, "0.01": None}


def test_startup_bench_json(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _json_stdout(capsys, ["bench", "startup", "--repeats", "1", "--budget", "21", "--json"])
    for key in ("first_iteration_s", "import_s", "help_s"):
        assert len(doc["rounds"][key]) == 1 and 0 < doc[key] < 300
    assert doc["import_s"] < doc["first_iteration_s"]  # the launch imports the loop, then works
    assert "numpy" in doc["heavy_imports_ms"]
    assert main(["bench", "startup", "--repeats", "0"]) == 2


def test_startup_bench_ends_a_launch_that_prints_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A study that hangs silently is killed at the timeout, not waited for forever."""
    from altraj.bench import startup

    monkeypatch.setattr(startup, "TIMEOUT_S", 0.5)
    monkeypatch.setattr(startup, "python_command", lambda *args: ["sh", "-c", "exec sleep 60"])
    with pytest.raises(RuntimeError, match=r"no first iteration row within 0\.5 s"):
        startup.first_iteration_s(tmp_path / "s.h5", 21)
