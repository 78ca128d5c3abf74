"""An untrimmable domain through ``altraj orchestrator`` (issue 13, item 11): like
``altraj study``, one line and exit 2, not a success "exhausted"."""

from __future__ import annotations

import pytest
from fault_cluster import FaultCluster

pytestmark = pytest.mark.zenoh


def test_an_untrimmable_domain_exits_2_in_one_line(faults: FaultCluster) -> None:
    """Elevator range -20..-15 deg where the vehicle trims at +2.5..+5.2 deg (MODEL.md):
    no trajectory can be flown; the orchestrator says so in one line, exit 2, and
    the store keeps the evaluations it paid for."""
    faults.configure(budget=30, initial_points=6, t_final_s=20.0)
    with faults.config_path.open("a", encoding="utf-8") as fh:
        fh.write("[domain]\ndelta_deg = [-20.0, -15.0]\n")
    proc = faults.start_study()
    for i in range(2):
        faults.start_model_worker(f"w{i}", cost_s=0.01)
    proc.wait(timeout=90)
    log = faults.run_log()
    assert proc.returncode == 2, log
    errors = [line for line in log.splitlines() if "error" in line]
    assert len(errors) == 1 and "cannot be trimmed" in errors[0], log
    assert "Traceback" not in log
    assert faults.finished_ids()  # the store keeps what was computed
