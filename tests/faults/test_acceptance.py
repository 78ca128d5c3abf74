"""End-to-end acceptance of the distributed service: ``altraj run`` on this machine."""

from __future__ import annotations

import json
import math

import h5py
import pytest
from fault_cluster import FaultCluster, assert_invariants

from altraj.common.processes import python_command

pytestmark = pytest.mark.zenoh


def test_altraj_run_completes_and_reports_error_vs_reference(faults: FaultCluster) -> None:
    """``altraj run --workers 2 --json`` on the default study, shortened ([stop] budget,
    [integrator] t_final_s only): it stops by its own rule, reports the error against
    the reference, and leaves a store that opens with plain h5py, job ids unique."""
    config = faults.tmp / "short.toml"
    config.write_text("[stop]\nbudget = 36\n[integrator]\nt_final_s = 40\n", encoding="utf-8")
    out = faults.tmp / "run.h5"
    cmd = python_command("-m", "altraj.orchestrator.cli", "run", "--workers", "2", "--cost", "0.05")
    cmd += ["--config", str(config), "--out", str(out), "--json", "--quiet"]
    proc = faults.start(cmd, "run")
    stdout, _ = proc.communicate(timeout=100)
    assert proc.returncode == 0, faults.log("run")
    summary = json.loads(stdout)
    assert summary["stop_reason"] in ("stagnation", "budget")
    assert 20 < summary["exact_calls"] <= 36 and summary["failed_calls"] == 0
    errors = summary["error_vs_reference"]
    # error_pct is the headline: the larger of the two means (docs/benchmarks.md, "Accuracy")
    assert set(errors) == {"alt_mean_pct", "mach_mean_pct", "error_pct"}
    assert all(math.isfinite(v) and 0 <= v < 1.0 for v in errors.values()), errors
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "altraj-study-1"
        ids = [s.decode() for s in f["doe/job_id"][()]]
        assert f["doe/z"].shape == (len(ids), 6) and f["doe/y"].shape == (len(ids), 4)
        assert "reason" in f["stop"].attrs and "reference" in f
    assert len(ids) == len(set(ids)) == summary["exact_calls"]
    assert_invariants(out, None)
