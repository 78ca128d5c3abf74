"""Per-iteration commits (orchestrator/iteration_files.py): what a reader sees between
compactions, a kill at any moment (real SIGKILLs of a writing process), an interrupted
write, a redone iteration, old stores with inline iterations, renamed stores."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from altraj.orchestrator import iteration_files
from altraj.orchestrator.iteration_files import COMPACT_MIN, committed_after, iterations_dir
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
    write_snapshot,
)


def _row(i: int) -> DoeRow:
    z = np.array([20000.0 + i, 5.0, 2.0, 1.0, 0.02, 100.0])
    return DoeRow(f"r{i:05d}", z, np.array([0.01, 0.1, -0.001, 20.0 + i]), iteration=i)


def _iteration(index: int, n: int = 9) -> IterationRecord:
    traj = TrajectoryArrays(
        t=np.linspace(0, 10, n) + index,
        states=np.full((n, 5), float(index)),
        z=np.ones((n, 6)),
        std=np.full((n, 4), 0.1),
        attrs={"status": "final_time", "message": ""},
        dense=np.zeros((n - 1, 5, 4)),
    )
    return IterationRecord(
        index, traj, np.ones((1, 6)), [f"it{index:04d}-00"], n_calls=index + 1,
        change=0.5, max_std=np.full(4, 0.1),
    )  # fmt: skip


def _record() -> StudyRecord:
    return StudyRecord(study="s", strategy="gp", seed=3, config_json="{}")


def _advance(store: StudyStore, index: int) -> None:
    """One iteration as the loop records it: a result, the iteration, its commit."""
    store.finished(_row(index))
    store.record.extra["last"] = index
    store.record.iterations.append(_iteration(index))
    store.commit_iterations()


def test_a_commit_writes_one_file_and_readers_see_it_before_any_compaction(tmp_path):
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    for i in range(3):
        _advance(store, i)
    with h5py.File(path) as f:  # no compaction yet: the snapshot file lags ...
        assert list(f["iterations"]) == [] and len(f["doe/z"]) == 0
    assert len(committed_after(path, 0, 3)) == 3  # ... and every iteration has its file
    assert [it.index for it in read_snapshot(path).iterations] == [0, 1, 2]
    assert read_snapshot(path).doe == []  # the results since are in the journal
    seen = load_study(path)
    assert [it.index for it in seen.iterations] == [0, 1, 2]
    assert seen.extra == {"last": 2}
    assert [r.job_id for r in seen.doe] == ["r00000", "r00001", "r00002"]
    np.testing.assert_array_equal(seen.iterations[2].trajectory.states, np.full((9, 5), 2.0))
    state = json.loads((iterations_dir(path) / "state.json").read_text())
    assert state == {"seq": 3, "extra": {"last": 2}}  # the resume state, once
    store.close()
    with h5py.File(path) as f:  # closed: the snapshot links every iteration (plain h5py)
        assert sorted(f["iterations"]) == ["0000", "0001", "0002"]
        assert f["iterations/0002/t"][0] == 2.0


def test_compactions_keep_the_snapshot_within_a_doubling_of_the_study(tmp_path):
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    lags = []
    for i in range(4 * COMPACT_MIN):
        _advance(store, i)
        with h5py.File(path) as f:  # rows the snapshot file lacks
            lags.append(i + 1 - len(f["doe/z"]))
    store.close()
    assert max(lags) < 2 * COMPACT_MIN  # the snapshot was rewritten now and then
    assert min(lags[COMPACT_MIN:]) == 0
    assert len(read_snapshot(path).iterations) == 4 * COMPACT_MIN


def test_a_failed_commit_is_one_line_and_keeps_what_was_committed(tmp_path, monkeypatch):
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    _advance(store, 0)

    class FullDisk:  # the iteration files' ``os``: fsync fails as on a full disk
        def __getattr__(self, name: str) -> object:
            return getattr(os, name)

        @staticmethod
        def fsync(fd: int) -> None:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(iteration_files, "os", FullDisk())
    with pytest.raises(StoreError, match=r"cannot write the snapshot.*journal are intact"):
        _advance(store, 1)
    monkeypatch.undo()
    assert not list(iterations_dir(path).glob("*.tmp"))
    seen = load_study(path)
    assert [it.index for it in seen.iterations] == [0] and seen.extra == {"last": 0}
    assert len(seen.doe) == 2  # the journal kept the result
    store.commit_iterations()  # the disk has room again: the same iteration commits
    assert [it.index for it in load_study(path).iterations] == [0, 1]
    store.close()


def test_a_kill_mid_commit_leaves_files_that_readers_ignore_and_the_writer_removes(tmp_path):
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    _advance(store, 0)
    _advance(store, 1)
    store.journal.close()  # as if killed after iteration 1's file, before its state:
    state = iterations_dir(path) / "state.json"
    state.write_text(json.dumps({"seq": 1, "extra": {"last": 0}}))
    (iterations_dir(path) / "000003-0002-0123abcd.h5.tmp").write_bytes(b"half an HDF5 file")
    seen = load_study(path)
    assert [it.index for it in seen.iterations] == [0] and seen.extra == {"last": 0}
    resumed = StudyStore.resume(path)
    assert not list(iterations_dir(path).glob("*.tmp"))
    assert len(committed_after(path, 0, 10**6)) == 1  # the uncommitted file is gone
    _advance(resumed, 1)
    resumed.close()
    assert [it.index for it in load_study(path).iterations] == [0, 1]


def test_a_redone_iteration_replaces_the_committed_one(tmp_path):
    """A resumed study that redoes its last iteration (same index, new content)."""
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    for i in range(3):
        _advance(store, i)
    store.close()
    resumed = StudyStore.resume(path)
    resumed.record.iterations.pop()
    resumed.flush()  # as Study.run does at a resume
    again = _iteration(2)
    again.trajectory.states[:] = 42.0
    resumed.record.iterations.append(again)
    resumed.record.extra["last"] = "redone"
    resumed.commit_iterations()
    resumed.journal.close()  # killed before any compaction
    seen = load_study(path)
    assert [it.index for it in seen.iterations] == [0, 1, 2]
    assert seen.iterations[2].trajectory.states[0, 0] == 42.0 and seen.extra["last"] == "redone"


def test_an_old_store_with_inline_iterations_reads_and_resumes(tmp_path):
    path = tmp_path / "old.h5"
    record = _record()
    record.doe = [_row(0), _row(1)]
    record.iterations = [_iteration(0), _iteration(1)]
    write_snapshot(path, record)  # no iteration files: the layout before issue 15
    with h5py.File(path) as f:
        assert isinstance(f["iterations"].get("0000", getlink=True), h5py.HardLink)
    assert [it.index for it in load_study(path).iterations] == [0, 1]
    store = StudyStore.resume(path)
    _advance(store, 2)
    store.close()
    seen = load_study(path)
    assert [it.index for it in seen.iterations] == [0, 1, 2]
    np.testing.assert_array_equal(seen.iterations[1].trajectory.t, _iteration(1).trajectory.t)
    assert len(list(iterations_dir(path).glob("*.h5"))) == 3  # migrated at the compaction


def test_a_renamed_store_reads_whole_and_a_missing_directory_is_one_line(tmp_path):
    path = tmp_path / "s.h5"
    store = StudyStore.create(path, _record())
    for i in range(3):
        _advance(store, i)
    store.close()
    other = tmp_path / "renamed.h5"
    shutil.copy(path, other)
    shutil.copy(journal_path(path), journal_path(other))
    shutil.copytree(iterations_dir(path), iterations_dir(other))
    shutil.rmtree(iterations_dir(path))
    assert [it.index for it in load_study(other).iterations] == [0, 1, 2]
    with pytest.raises(StoreError, match=r"s\.h5\.iterations/ \(copy, move or rename"):
        load_study(path)


def test_a_new_study_over_an_old_one_leaves_none_of_its_files(tmp_path):
    path = tmp_path / "s.h5"
    old = StudyStore.create(path, _record())
    for i in range(3):
        _advance(old, i)
    old.journal.close()
    old.os_lock.release()  # killed
    new = StudyStore.create(path, _record())  # --force
    assert load_study(path).iterations == [] and not list(iterations_dir(path).iterdir())
    new.close()


WRITER = """
import sys, time
import numpy as np
sys.path.insert(0, {tests!r})
from test_store_commits import _advance, _record
from altraj.orchestrator.store import StudyStore

path = {path!r}
try:
    store = StudyStore.resume(path)
except Exception:
    store = StudyStore.create(path, _record())
start = len(store.record.iterations)
for i in range(start, start + 100000):
    _advance(store, i)
    print(i, flush=True)  # committed: must survive the kill
"""


def test_sigkill_at_random_moments_never_loses_a_committed_iteration(tmp_path):
    """A real process commits iterations as fast as it can (compactions included) and is
    SIGKILLed at random moments, then resumed by the next round: every round's store
    reads, holds every iteration the killed process reported committed, in order, with
    the resume state of the last one and the journal's results."""
    path = str(tmp_path / "s.h5")
    script = WRITER.format(tests=str(Path(__file__).parent), path=path)
    rng = random.Random(15)
    committed = -1
    for _ in range(6):
        proc = subprocess.Popen(
            [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=os.environ
        )
        assert proc.stdout is not None
        first = proc.stdout.readline()  # running (imports done, one iteration committed)
        assert first.strip(), "the writer did not start"
        time.sleep(rng.uniform(0.05, 1.0))
        proc.send_signal(signal.SIGKILL)
        rest = proc.stdout.read()
        proc.wait()
        reported = [int(line) for line in (first + rest).split()]
        committed = max(committed, *reported)
        seen = load_study(path)
        indices = [it.index for it in seen.iterations]
        assert indices == list(range(len(indices)))  # in order, none twice
        assert len(indices) >= committed + 1  # nothing reported committed is lost
        assert seen.extra["last"] == indices[-1]
        ids = [r.job_id for r in seen.doe]
        assert len(set(ids)) == len(ids) and ids[: committed + 1] == [
            f"r{i:05d}" for i in range(committed + 1)
        ]
        states = seen.iterations[-1].trajectory.states
        np.testing.assert_array_equal(states, np.full((9, 5), float(indices[-1])))
    assert committed > 2 * COMPACT_MIN  # compactions happened in between
