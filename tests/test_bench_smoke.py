"""Smoke tests of ``altraj bench model|decision|robustness`` at minimal sizes.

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


def test_checkpoints_hold_the_last_value_and_start_unknown() -> None:
    curve = [{"calls": 20, "e": 1.0}, {"calls": 24, "e": 0.5}, {"calls": 27, "e": 0.2}]
    values = on_checkpoints(curve, [10, 20, 25, 40], "e")
    assert math.isnan(values[0])
    assert values[1:] == [1.0, 0.5, 0.2]


def test_run_task_curve_has_errors(tmp_path: Path) -> None:
    config = StudyConfig()
    reference = cached_reference(config, tmp_path)
    result = run_task(Task("gp", 0, 24, (20, 24)), config.model_dump_json(), reference)
    calls = [p["calls"] for p in result["curve"]]
    assert calls[0] == 20 and calls[-1] <= 24 and calls == sorted(calls)
    assert all(p["alt_pct"] >= 0 and p["mach_pct"] >= 0 for p in result["curve"])


def test_robustness_bench_writes_valid_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["bench", "robustness", "--reps", "1", "--budget", "22", "--checkpoints", "20,22"]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path)]) == 0
    assert "exact calls at stop" in capsys.readouterr().out
    robustness = load_robustness(tmp_path / "robustness.json")  # the report's schema check
    assert list(robustness.strategies) == ["gp", "goal", "random", "none"]
    doc = json.loads((tmp_path / "robustness.json").read_text())
    assert doc["reference_exact_calls"] >= doc["reference_rhs_evaluations"] > 0
    assert doc["stagnation"]["n_runs"] == 1
    assert {r["strategy"] for r in doc["runs"]} == {"gp", "goal", "random", "none", "gp-stagnation"}
    with (tmp_path / "robustness.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows and set(rows[0]) == {"strategy", "seed", "calls", "alt_pct", "mach_pct"}


def test_tolerance_bench_reports_convergence(capsys):
    assert main(["bench", "tolerance", "--halvings", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    first, second = out["rows"]
    assert first["rhs_evaluations"] > 0 and second["dh_pct"] is not None
    assert first["converged"] in (True, False)
