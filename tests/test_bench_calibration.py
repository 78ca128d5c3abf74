"""``altraj bench calibration`` end to end at a minimal size: the JSON has the coverage
object overall and per phase, the replayed error stop and the cost ratio."""

from __future__ import annotations

import json

from altraj.orchestrator.cli import main


def test_calibration_bench_json(capsys, tmp_path):
    argv = ["bench", "calibration", "--seeds", "1", "--budget", "34", "--json"]
    assert main([*argv, "--out", str(tmp_path / "c.json")]) == 0
    doc = json.loads(capsys.readouterr().out)
    cov = doc["coverage"]
    assert set(cov) >= {"alt", "mach", "before_stagnation", "after_stagnation"}
    assert cov["iterations"] > 0 and 0.0 <= cov["alt"] <= 1.0 and 0.0 <= cov["mach"] <= 1.0
    assert doc["error_stop"]["studies"] == 1 and doc["cost"]["estimate_over_trajectory_median"] > 0
    assert doc["cost"]["mixture_over_trajectory_median"] > 0  # the default draws are on
    row = doc["studies"][0]["rows"][-1]
    assert row["estimated_pct"][0] > 0 and row["true_pct"][0] > 0
    assert json.loads((tmp_path / "c.json").read_text())["seeds"] == 1
