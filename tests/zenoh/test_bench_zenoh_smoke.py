"""``altraj bench dispatch`` and ``altraj bench speedup`` with tiny sizes: they finish
and report sane numbers (real processes over Zenoh on 127.0.0.1)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from zenoh_cluster import ENV, ROOT

pytestmark = pytest.mark.zenoh


def _bench(*args: str, timeout: float) -> dict:
    cmd = [sys.executable, "-P", "-m", "altraj.orchestrator.cli", "bench", *args, "--json"]
    done = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, timeout=timeout, check=False)
    assert done.returncode == 0, done.stderr.decode()[-3000:]
    return json.loads(done.stdout.decode().strip().splitlines()[-1])


def test_bench_dispatch_tiny() -> None:
    out = _bench(
        "dispatch",
        "--jobs",
        "40",
        "--repeats",
        "1",
        "--sleep-workers",
        "3",
        "--sleep-ms",
        "20",
        "--sleep-jobs",
        "3",
        "--threads",
        "2",
        timeout=120,
    )
    for name in ("pool", "raw", "full"):
        row = out["noop"][name]
        assert row["jobs"] == 40 and 0 < row["us_per_job"] < 1e6, (name, row)
    assert out["noop"]["full"]["recorded"] == 40 + 2 * 5  # warm-up included, each once
    assert out["noop"]["full"]["rejected"] == 0
    assert out["full_over_raw"] > 0
    for name in ("raw", "full"):  # /proc counts in 10 ms ticks: a tiny batch may read 0
        cpu = out["noop"][name]["cpu_us_per_job"]
        assert cpu["orchestrator"] > 0 and 0 <= cpu["workers"] < 1e6, (name, cpu)
    (sleep,) = out["sleep"]
    assert sleep["workers"] == 3 and sleep["jobs"] == 9
    assert 0 < sleep["efficiency"] <= 1.05  # nothing beats the ideal


def test_bench_speedup_tiny() -> None:
    out = _bench("speedup", "--cost", "0", "--workers", "2", "--budget", "24", timeout=180)
    assert out["reference_calls"] > 0 and out["direct_s"] == 0
    assert {(r["mode"], r["workers"]) for r in out["runs"]} == {("sync", 2), ("async", 2)}
    for row in out["runs"]:
        assert 20 <= row["exact_calls"] <= 24, row
        assert row["wall_s"] > 0 and row["iterations"] >= 1
        assert row["error_vs_reference"] is not None
        # every worker-second of the run is busy or idle in one phase (10 ms samples)
        spent = row["busy_worker_s"] + sum(row["idle_worker_s"].values())
        assert abs(spent - 2 * row["wall_s"]) < 0.1, row
        assert 0 <= row["loop_s"] <= row["wall_s"] and row["load_start"] >= 0
        assert len(row["selected"]) == len(row["idle_slots"]) == row["iterations"]
