"""``altraj bench calibration`` end to end at a minimal size: the JSON has the coverage
object overall and per phase, the replayed error stop and the cost ratio."""

from __future__ import annotations

import json

from altraj.bench.calibration import IterationRow, StudyRows, stagnation_sweep
from altraj.orchestrator.cli import main


def test_calibration_bench_json(capsys, tmp_path):
    argv = ["bench", "calibration", "--seeds", "1", "--budget", "34", "--json"]
    compare = ["--compare-calibrations", "none,loo-kriging"]
    assert main([*argv, *compare, "--out", str(tmp_path / "c.json")]) == 0
    doc = json.loads(capsys.readouterr().out)
    compared = doc["compared_calibrations"]
    assert compared["none"]["coverage"] == doc["coverage"]  # the configured one, rescored
    assert compared["none"]["error_stop"] == doc["error_stop"]
    assert 0.0 <= compared["loo-kriging"]["coverage"]["alt"] <= 1.0
    cov = doc["coverage"]
    assert set(cov) >= {"alt", "mach", "before_stagnation", "after_stagnation"}
    assert cov["iterations"] > 0 and 0.0 <= cov["alt"] <= 1.0 and 0.0 <= cov["mach"] <= 1.0
    assert doc["error_stop"]["studies"] == 1 and doc["cost"]["estimate_over_trajectory_median"] > 0
    assert doc["cost"]["mixture_over_trajectory_median"] > 0  # the default draws are on
    cost = doc["cost"]  # each row's sum exceeds both its terms, so the medians do too
    assert cost["estimate_and_mixture_over_trajectory_median"] >= max(
        cost["estimate_over_trajectory_median"], cost["mixture_over_trajectory_median"]
    )
    row = doc["studies"][0]["rows"][-1]
    assert row["estimated_pct"][0] > 0 and row["true_pct"][0] > 0
    assert json.loads((tmp_path / "c.json").read_text())["seeds"] == 1


def test_calibration_bench_refuses_an_unknown_calibration_before_any_study(capsys):
    argv = ["bench", "calibration", "--seeds", "1", "--compare-calibrations", "none,bogus"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "unknown 'bogus'" in err and "loo-kriging" in err and "Traceback" not in err


def _row(calls: int, change: float | None, true_max: float) -> IterationRow:
    return IterationRow(
        calls, change, [0.0, 0.0], [true_max, 0.0], [1.0, 1.0], None, 1.0, 1.0, None
    )


def test_stagnation_sweep_replays_each_tolerance_on_the_same_rows():
    """Two studies whose change falls 1e-3 -> 1e-6; a tighter tolerance stops later, at a
    smaller true error, and a tolerance never reached stops nothing."""
    changes = [None, 1e-3, 5e-5, 5e-5, 2e-6, 2e-6, 2e-6]
    errors = [1.0, 0.1, 0.02, 0.02, 0.005, 0.004, 0.003]
    studies = [
        StudyRows(
            seed,
            rows=[
                _row(20 + 2 * k + seed, c, e)
                for k, (c, e) in enumerate(zip(changes, errors, strict=True))
            ],
        )
        for seed in (0, 1)
    ]
    loose, tight, never = stagnation_sweep(studies, [1e-4, 3e-6, 1e-7], 0.01, patience=2)
    assert (loose["reached"], loose["median_calls"], loose["reliability"]) == (2, 26.5, 0.0)
    assert (tight["reached"], tight["median_calls"], tight["reliability"]) == (2, 30.5, 1.0)
    assert never["reached"] == 0 and never["median_calls"] is None
