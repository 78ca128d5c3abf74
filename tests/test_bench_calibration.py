"""``altraj bench calibration`` end to end at a minimal size: the JSON has the coverage
object overall and per phase, the replayed error stop and the cost ratio."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.stats import norm

from altraj.bench.calibration import (
    IterationRow,
    StudyRows,
    coverage_ci,
    known_bias_half_width,
    output_z_squared,
    stagnation_sweep,
)
from altraj.orchestrator.cli import main


def test_calibration_bench_json(capsys, tmp_path):
    argv = ["bench", "calibration", "--seeds", "1", "--budget", "34", "--json"]
    compare = ["--compare-calibrations", "none,loo-kriging", "--output-z2"]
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
    for phase in ("overall", "before_stagnation"):  # one study: the interval is the value
        lo, hi = doc["coverage_ci"][phase]["alt"]
        value = cov["alt"] if phase == "overall" else cov[phase]["alt"]
        assert lo == pytest.approx(value) and hi == pytest.approx(value)
    assert doc["diagnostics"]["overall"]["z2"]["alt"] > 0
    assert set(compared["loo-kriging"]) >= {"coverage_ci", "diagnostics"}
    row = doc["studies"][0]["rows"][-1]
    assert row["estimated_pct"][0] > 0 and row["true_pct"][0] > 0
    scored = doc["output_z2"]["overall"]  # every GP output scored against the exact model
    assert scored["iterations"] == cov["iterations"]
    assert all(scored[name]["mean"] > 0 for name in ("CD", "CL", "Cm", "mdot_air"))
    assert json.loads((tmp_path / "c.json").read_text())["seeds"] == 1
    assert main(["bench", "calibration", "--merge", str(tmp_path / "c.json"), "--json"]) == 0
    merged = json.loads(capsys.readouterr().out)  # the saved rows give the same summary
    keys = ("coverage", "coverage_ci", "diagnostics", "output_z2", "error_stop")
    for key in (*keys, "compared_calibrations"):
        assert merged[key] == doc[key]


def test_merge_refuses_a_file_that_is_not_a_bench_output(capsys, tmp_path):
    (tmp_path / "x.json").write_text('{"studies": [{"seed": 0}]}')
    assert main(["bench", "calibration", "--merge", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "not a calibration bench --out file" in err and "Traceback" not in err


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


def test_known_bias_half_width_holds_the_level_of_the_shifted_normal():
    b = np.array([0.0, 0.3, -1.0, 2.5, 0.7])
    s = np.array([1.0, 1.0, 0.5, 1.0, 0.0])
    c = known_bias_half_width(b, s, 0.9)
    assert c[0] == pytest.approx(norm.ppf(0.95), rel=1e-9)  # no bias: the usual z s
    assert c[-1] == pytest.approx(0.7)  # no GP part: the bias itself
    for bi, si, ci in zip(b[1:4], s[1:4], c[1:4], strict=True):

        def excess(x, bi=bi, si=si):
            return norm.cdf((x - bi) / si) - norm.cdf((-x - bi) / si) - 0.9

        assert ci == pytest.approx(brentq(excess, 0.0, 20.0), rel=1e-9)


def _coverage_row(coverage: float) -> IterationRow:
    return IterationRow(20, None, [0.0, 0.0], [0.0, 0.0], [coverage, 1.0], None, 1.0, 1.0, None)


def test_coverage_ci_resamples_studies_not_iterations():
    """Ten studies, half covering every node and half none: the interval of the pooled
    coverage is about 0.5 +- 1.96 sqrt(0.25 / 10); repeating each study's row 50 times
    (correlated iterations) must not narrow it, and a constant coverage has no width."""
    few = [[_coverage_row(float(k % 2))] for k in range(10)]
    many = [rows * 50 for rows in few]
    lo, hi = coverage_ci(few)["alt"]
    assert 0.15 < lo < 0.35 and 0.65 < hi < 0.85
    assert coverage_ci(many)["alt"] == pytest.approx([lo, hi])
    assert coverage_ci(many)["mach"] == pytest.approx([1.0, 1.0])


def test_output_z_squared_scores_each_output_by_its_own_variance_at_each_node():
    """e_j^2 / C_j[i, i] averaged over the nodes per output, whatever the off-diagonal
    entries; a node where an output's variance is 0 is left out of that output's mean."""
    rng = np.random.default_rng(3)
    n = 5
    errors = rng.normal(size=(n, 4))
    root = rng.normal(size=(4, n, n))
    covariance = root @ np.swapaxes(root, 1, 2)  # (4, n, n), full off-diagonals
    covariance[2, 0, :] = covariance[2, :, 0] = 0.0  # output 2 known exactly at node 0
    expected = [
        np.mean([errors[i, j] ** 2 / covariance[j, i, i] for i in range(n) if covariance[j, i, i]])
        for j in range(4)
    ]
    np.testing.assert_allclose(output_z_squared(errors, covariance), expected, rtol=1e-12)
