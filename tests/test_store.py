"""The study store: snapshot round trip, journal durability, resume merging."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.orchestrator.journal import Journal, read_journal
from altraj.orchestrator.store import (
    DoeRow,
    IterationRecord,
    StoreError,
    StudyRecord,
    StudyStore,
    TrajectoryArrays,
    journal_path,
    load_study,
    read_snapshot,
)


def _row(i: int, ok: bool = True) -> DoeRow:
    z = np.array([20000.0 + i, 5.0, 2.0, 1.0, 0.02, 100.0])
    y = np.array([0.01, 0.1, -0.001, 20.0 + i]) if ok else None
    return DoeRow(
        f"doe-{i:02d}",
        z,
        y,
        iteration=0,
        worker="w1",
        wall_s=0.5,
        failure_class="" if ok else "permanent",
        message="" if ok else "diverged",
    )


def _record() -> StudyRecord:
    return StudyRecord(study="s", strategy="gp", seed=3, config_json="{}")


def _iteration(index: int) -> IterationRecord:
    n = 7
    traj = TrajectoryArrays(
        t=np.linspace(0, 10, n),
        states=np.ones((n, 5)),
        z=np.ones((n, 6)),
        std=np.full((n, 4), 0.1),
        attrs={"status": "final_time", "message": ""},
    )
    return IterationRecord(
        index,
        traj,
        np.ones((2, 6)),
        ["a", "b"],
        n_calls=20,
        change=float("inf"),
        max_std=np.full(4, 0.1),
    )


def test_snapshot_round_trip(tmp_path):
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    store.finished(_row(0), _row(1, ok=False))
    store.record.iterations.append(_iteration(0))
    store.record.stop_reason, store.record.stop_message = "budget", "done"
    store.close()
    back = read_snapshot(path)
    assert [r.job_id for r in back.doe] == ["doe-00", "doe-01"]
    assert back.doe[0].ok and not back.doe[1].ok
    assert back.doe[1].failure_class == "permanent" and back.doe[1].message == "diverged"
    np.testing.assert_array_equal(back.doe[0].z, _row(0).z)
    np.testing.assert_array_equal(back.doe[0].y, _row(0).y)
    assert back.iterations[0].selected_job_ids == ["a", "b"]
    assert np.isinf(back.iterations[0].change)
    np.testing.assert_array_equal(back.iterations[0].trajectory.std, np.full((7, 4), 0.1))
    assert back.iterations[0].trajectory.attrs["status"] == "final_time"
    assert (back.stop_reason, back.stop_message) == ("budget", "done")
    Z, Y = back.ok_arrays()
    assert Z.shape == (1, 6) and Y.shape == (1, 4)


def test_duplicate_results_never_enter_twice(tmp_path):
    store = StudyStore.create(tmp_path / "s.h5", _record())
    assert len(store.finished(_row(0))) == 1
    assert store.finished(_row(0)) == []
    assert len(store.finished(_row(0), _row(1))) == 1
    store.close()
    assert [r.job_id for r in load_study(tmp_path / "s.h5").doe] == ["doe-00", "doe-01"]


def test_resume_merges_journal_after_a_kill(tmp_path):
    """Results journaled after the last snapshot are recovered; unfinished ones are pending."""
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    for i in range(3):
        store.submitted(f"doe-{i:02d}", _row(i).z, 0)
    store.finished(_row(0))
    store.flush()
    store.finished(_row(1))  # journaled, not yet in the snapshot: as if killed here
    store.journal.close()
    assert [r.job_id for r in read_snapshot(path).doe] == ["doe-00"]
    resumed = load_study(path)
    assert [r.job_id for r in resumed.doe] == ["doe-00", "doe-01"]
    assert list(resumed.pending) == ["doe-02"]


def test_torn_journal_line_is_dropped(tmp_path):
    path = tmp_path / "j"
    journal = Journal(path)
    journal.append({"event": "finished", "job_id": "a"})
    journal.close()
    with open(path, "ab") as f:
        f.write(b'{"event": "finished", "job_')  # a write cut by SIGKILL
    assert read_journal(path) == [{"event": "finished", "job_id": "a"}]


def test_group_commit_writes_all_events(tmp_path):
    journal = Journal(tmp_path / "j")
    journal.append(*({"event": "submitted", "job_id": str(i)} for i in range(50)))
    journal.close()
    assert len(read_journal(tmp_path / "j")) == 50


def test_journal_refuses_nan(tmp_path):
    journal = Journal(tmp_path / "j")
    with pytest.raises(ValueError):
        journal.append({"event": "finished", "y": float("nan")})
    journal.close()


def test_not_a_store_is_a_clear_error(tmp_path):
    bogus = tmp_path / "x.h5"
    bogus.write_bytes(b"not hdf5")
    with pytest.raises(StoreError, match="cannot open"):
        read_snapshot(bogus)
    with pytest.raises(StoreError, match="cannot open"):
        read_snapshot(tmp_path / "missing.h5")


def test_snapshot_is_atomic(tmp_path):
    """A leftover temporary file (a kill during a snapshot) does not spoil the store."""
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    store.finished(_row(0))
    store.flush()
    (tmp_path / "s.h5.tmp").write_bytes(b"half written")
    store.finished(_row(1))
    store.flush()
    store.journal.close()
    assert [r.job_id for r in read_snapshot(path).doe] == ["doe-00", "doe-01"]
    assert journal_path(path).exists()


def test_a_short_journal_write_raises_and_leaves_no_torn_line(tmp_path, monkeypatch):
    """A disk that accepts only part of a write: not acknowledged, nothing half kept."""
    import os

    from altraj.orchestrator import journal as journal_module

    path = tmp_path / "j"
    journal = Journal(path)
    journal.append({"event": "finished", "job_id": "a"})
    real_write = os.write
    calls = {"n": 0}

    def short_then_full_disk(fd, data):
        calls["n"] += 1
        if calls["n"] == 1:
            return real_write(fd, bytes(data[:5]))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(journal_module.os, "write", short_then_full_disk)
    with pytest.raises(OSError, match="No space"):
        journal.append({"event": "finished", "job_id": "b"})
    monkeypatch.setattr(journal_module.os, "write", real_write)
    journal.append({"event": "finished", "job_id": "c"})
    journal.close()
    assert [e["job_id"] for e in read_journal(path)] == ["a", "c"]


def test_jobs_submitted_or_finished_together_share_one_fsync(tmp_path, monkeypatch):
    """Group commit: an iteration's submissions and the results that arrive together
    are each made durable by one fsync, and all of them are in the journal."""
    import altraj.orchestrator.journal as journal_module

    store = StudyStore.create(tmp_path / "s.h5", _record())
    fsyncs: list[int] = []
    real_fsync = journal_module.os.fsync
    monkeypatch.setattr(
        journal_module.os, "fsync", lambda fd: (fsyncs.append(fd), real_fsync(fd))[1]
    )
    store.submitted_many([(f"j{i}", np.full(6, float(i)), 1) for i in range(5)])
    assert len(fsyncs) == 1
    store.finished(*(_row(i) for i in range(3)))
    assert len(fsyncs) == 2
    events = read_journal(tmp_path / "s.h5.journal")
    assert [e["event"] for e in events] == ["submitted"] * 5 + ["finished"] * 3
    store.close()
