"""Smoke test of ``altraj bench store`` at a minimal size: it runs end to end through
the real store and reports only computed values (figures: docs/benchmarks.md, Store)."""

from __future__ import annotations

import json

import pytest

from altraj.orchestrator.cli import main


def test_store_bench_json(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    argv = ["bench", "store", "--iterations", "20", "--checkpoints", "2", "--repeats", "1"]
    assert main([*argv, "--steps", "5", "--dir", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["iterations"] for r in doc["checkpoints"]] == [10, 20]
    assert [r["points"] for r in doc["checkpoints"]] == [20 + 4 * 10, 20 + 4 * 20]
    for row in doc["checkpoints"]:
        assert 0 < row["commit_ms"] <= row["commit_max_ms"] and row["whole_ms"] > 0
        assert row["commit_cpu_ms"] >= 0
        assert row["ratio"] == pytest.approx(row["whole_ms"] / row["commit_ms"])
    assert doc["fsync_floor_ms"] > 0 and list(tmp_path.iterdir()) == []  # cleaned up


def test_store_bench_refuses_bad_sizes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "store", "--iterations", "0"]) == 2
    assert main(["bench", "store", "--dir", "/no/such/dir"]) == 2
    assert "no such directory" in capsys.readouterr().err
