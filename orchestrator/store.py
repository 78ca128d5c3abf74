"""The study store: one HDF5 file per study plus its journal.

Layout (documented in docs/store.md)::

    /                      attrs: format, study, strategy, seed, config (JSON), written,
                           provenance (JSON: versions, git commit, config hash)
    /doe                   one row per finished job (ok or failed), in finishing order
        z (n,6) y (n,4; NaN when failed) job_id iteration attempt worker wall_s
        status ("ok"|"failed") failure_class message
    /iterations/NNNN       one group per iteration of the loop
        t (N,) states (N,5) z (N,6) std (N,4)  selected_z (k,6) selected_job_ids (k,)
        band_lo band_hi (N,3), when a trajectory band was computed (docs/band.md)
        attrs: n_calls, change, max_std (4,), fit_s, trajectory_s, status, message
    /stop                  attrs: reason, message (absent while running)
    /reference             t states z, attrs: rhs_evaluations, exact_calls, wall_s

Durability: every finished evaluation is first appended to ``<file>.journal``
(fsync'd, see :mod:`altraj.orchestrator.journal`); the HDF5 file is a snapshot rewritten
atomically (temporary file, fsync, rename) after each iteration, so a kill at
any moment leaves the previous snapshot readable and the journal holding every
evaluation since. :func:`load_study` merges the two.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y, N_Z
from altraj.common.errors import UserError
from altraj.orchestrator.journal import Journal, read_journal

STORE_FORMAT = "altraj-study-1"
_STR = h5py.string_dtype()


class StoreError(UserError):
    """The store cannot be read or does not belong to this study."""


@dataclass
class DoeRow:
    """One finished job. ``y`` is None when the evaluation failed."""

    job_id: str
    z: NDArray[np.float64]
    y: NDArray[np.float64] | None
    iteration: int
    attempt: int = 1
    worker: str = "local"
    wall_s: float = 0.0
    failure_class: str = ""
    message: str = ""
    log_tail: str = ""

    @property
    def ok(self) -> bool:
        return self.y is not None

    def to_event(self) -> dict[str, Any]:
        return {
            "event": "finished",
            "job_id": self.job_id,
            "z": self.z.tolist(),
            "y": None if self.y is None else self.y.tolist(),
            "iteration": self.iteration,
            "attempt": self.attempt,
            "worker": self.worker,
            "wall_s": self.wall_s,
            "failure_class": self.failure_class,
            "message": self.message,
            "log_tail": self.log_tail,
        }

    @classmethod
    def from_event(cls, e: dict[str, Any]) -> DoeRow:
        y = e.get("y")
        return cls(
            job_id=str(e["job_id"]),
            z=np.asarray(e["z"], dtype=float),
            y=None if y is None else np.asarray(y, dtype=float),
            iteration=int(e["iteration"]),
            attempt=int(e.get("attempt", 1)),
            worker=str(e.get("worker", "")),
            wall_s=float(e.get("wall_s", 0.0)),
            failure_class=str(e.get("failure_class", "")),
            message=str(e.get("message", "")),
            log_tail=str(e.get("log_tail", "")),
        )


@dataclass
class TrajectoryArrays:
    """A trajectory as stored: accepted step times [s], states (r [m], v [m/s],
    gamma [rad], m [kg], downrange [m]), z at each step, optional GP std (N,4), and
    the optional trajectory band (N,k): bounds of the first k columns of z at each
    step (docs/band.md)."""

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    z: NDArray[np.float64]
    std: NDArray[np.float64] | None = None
    attrs: dict[str, Any] = field(default_factory=dict)
    band_lo: NDArray[np.float64] | None = None
    band_hi: NDArray[np.float64] | None = None
    dense: NDArray[np.float64] | None = None  # (N-1, 5, 4) interpolants (rk45.DenseSolution)


@dataclass
class IterationRecord:
    index: int
    trajectory: TrajectoryArrays
    selected_z: NDArray[np.float64]
    selected_job_ids: list[str]
    n_calls: int
    change: float
    max_std: NDArray[np.float64]
    fit_s: float = 0.0
    trajectory_s: float = 0.0


@dataclass
class StudyRecord:
    """Everything a study has produced; what the snapshot holds."""

    study: str
    strategy: str
    seed: int
    config_json: str
    doe: list[DoeRow] = field(default_factory=list)
    iterations: list[IterationRecord] = field(default_factory=list)
    pending: dict[str, tuple[NDArray[np.float64], int]] = field(default_factory=dict)
    stop_reason: str = ""
    stop_message: str = ""
    reference: TrajectoryArrays | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)  # orchestrator/provenance.py

    def ok_arrays(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(Z, Y) of the successful evaluations, the GP training set."""
        rows = [r for r in self.doe if r.ok]
        if not rows:
            return np.empty((0, N_Z)), np.empty((0, N_Y))
        return np.array([r.z for r in rows]), np.array([r.y for r in rows])

    @property
    def finished_ids(self) -> set[str]:
        return {r.job_id for r in self.doe}


def write_trajectory(group: h5py.Group, traj: TrajectoryArrays) -> None:
    """Write a trajectory into an HDF5 group (shared by the study and the reference files)."""
    group.create_dataset("t", data=traj.t)
    group.create_dataset("states", data=traj.states)
    group.create_dataset("z", data=traj.z)
    if traj.std is not None:
        group.create_dataset("std", data=traj.std)
    if traj.band_lo is not None and traj.band_hi is not None:
        group.create_dataset("band_lo", data=traj.band_lo)
        group.create_dataset("band_hi", data=traj.band_hi)
    if traj.dense is not None:
        group.create_dataset("dense", data=traj.dense)
    for key, value in traj.attrs.items():
        group.attrs[key] = value


def read_trajectory(group: h5py.Group) -> TrajectoryArrays:
    """Read a trajectory written by :func:`write_trajectory`."""
    return TrajectoryArrays(
        t=group["t"][()],
        states=group["states"][()],
        z=group["z"][()],
        std=group["std"][()] if "std" in group else None,
        attrs={k: _plain(v) for k, v in group.attrs.items()},
        band_lo=group["band_lo"][()] if "band_lo" in group else None,
        band_hi=group["band_hi"][()] if "band_hi" in group else None,
        dense=group["dense"][()] if "dense" in group else None,
    )


def _plain(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _write_doe(group: h5py.Group, rows: list[DoeRow]) -> None:
    n = len(rows)
    group.create_dataset("z", data=np.array([r.z for r in rows]).reshape(n, N_Z))
    nan = np.full(N_Y, np.nan)
    group.create_dataset(
        "y", data=np.array([nan if r.y is None else r.y for r in rows]).reshape(n, N_Y)
    )
    group.create_dataset("job_id", data=[r.job_id for r in rows], dtype=_STR)
    group.create_dataset("iteration", data=np.array([r.iteration for r in rows], dtype=np.int64))
    group.create_dataset("attempt", data=np.array([r.attempt for r in rows], dtype=np.int64))
    group.create_dataset("worker", data=[r.worker for r in rows], dtype=_STR)
    group.create_dataset("wall_s", data=np.array([r.wall_s for r in rows], dtype=float))
    group.create_dataset("status", data=["ok" if r.ok else "failed" for r in rows], dtype=_STR)
    group.create_dataset("failure_class", data=[r.failure_class for r in rows], dtype=_STR)
    group.create_dataset("message", data=[r.message for r in rows], dtype=_STR)
    group.create_dataset("log_tail", data=[r.log_tail for r in rows], dtype=_STR)


def _read_doe(group: h5py.Group) -> list[DoeRow]:
    def strings(name: str) -> list[str]:
        return [s.decode() if isinstance(s, bytes) else str(s) for s in group[name][()]]

    z, y = group["z"][()], group["y"][()]
    ids, workers, status = strings("job_id"), strings("worker"), strings("status")
    classes, messages, tails = strings("failure_class"), strings("message"), strings("log_tail")
    return [
        DoeRow(
            job_id=ids[i],
            z=z[i],
            y=y[i] if status[i] == "ok" else None,
            iteration=int(group["iteration"][i]),
            attempt=int(group["attempt"][i]),
            worker=workers[i],
            wall_s=float(group["wall_s"][i]),
            failure_class=classes[i],
            message=messages[i],
            log_tail=tails[i],
        )
        for i in range(len(ids))
    ]


def write_snapshot(path: str | Path, record: StudyRecord) -> None:
    """Write the whole study to ``path`` atomically (temporary file, fsync, rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs.update(
            {
                "format": STORE_FORMAT,
                "study": record.study,
                "strategy": record.strategy,
                "seed": record.seed,
                "config": record.config_json,
                "written": time.time(),
                "extra": json.dumps(record.extra),
                "provenance": json.dumps(record.provenance),
            }
        )
        _write_doe(f.create_group("doe"), record.doe)
        iterations = f.create_group("iterations")
        for it in record.iterations:
            g = iterations.create_group(f"{it.index:04d}")
            write_trajectory(g, it.trajectory)
            g.create_dataset("selected_z", data=np.asarray(it.selected_z).reshape(-1, N_Z))
            g.create_dataset("selected_job_ids", data=it.selected_job_ids, dtype=_STR)
            g.attrs.update(
                {
                    "index": it.index,
                    "n_calls": it.n_calls,
                    "change": it.change,
                    "max_std": np.asarray(it.max_std, dtype=float),
                    "fit_s": it.fit_s,
                    "trajectory_s": it.trajectory_s,
                }
            )
        if record.stop_reason:
            stop = f.create_group("stop")
            stop.attrs.update({"reason": record.stop_reason, "message": record.stop_message})
        if record.reference is not None:
            write_trajectory(f.create_group("reference"), record.reference)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def read_snapshot(path: str | Path) -> StudyRecord:
    """Read a snapshot written by :func:`write_snapshot` (without its journal)."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except (OSError, FileNotFoundError) as exc:
        raise StoreError(f"{path}: cannot open as an altraj study store: {exc}") from None
    with f:
        if _plain(f.attrs.get("format")) != STORE_FORMAT:
            raise StoreError(
                f"{path}: not an altraj study store (format {f.attrs.get('format')!r})"
            )
        record = StudyRecord(
            study=_plain(f.attrs["study"]),
            strategy=_plain(f.attrs["strategy"]),
            seed=int(f.attrs["seed"]),
            config_json=_plain(f.attrs["config"]),
            doe=_read_doe(f["doe"]),
            extra=json.loads(_plain(f.attrs.get("extra", "{}"))),
            provenance=json.loads(_plain(f.attrs.get("provenance", "{}"))),
        )
        for name in sorted(f["iterations"]):
            g = f["iterations"][name]
            record.iterations.append(
                IterationRecord(
                    index=int(g.attrs["index"]),
                    trajectory=read_trajectory(g),
                    selected_z=g["selected_z"][()],
                    selected_job_ids=[_plain(s) for s in g["selected_job_ids"][()]],
                    n_calls=int(g.attrs["n_calls"]),
                    change=float(g.attrs["change"]),
                    max_std=np.asarray(g.attrs["max_std"]),
                    fit_s=float(g.attrs["fit_s"]),
                    trajectory_s=float(g.attrs["trajectory_s"]),
                )
            )
        if "stop" in f:
            record.stop_reason = _plain(f["stop"].attrs["reason"])
            record.stop_message = _plain(f["stop"].attrs["message"])
        if "reference" in f:
            record.reference = read_trajectory(f["reference"])
    return record


def journal_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".journal")


def load_study(path: str | Path) -> StudyRecord:
    """The snapshot merged with its journal: every finished job exactly once, and the
    jobs submitted but not finished (to be re-submitted on resume)."""
    record = read_snapshot(path)
    done = record.finished_ids
    submitted: dict[str, tuple[NDArray[np.float64], int]] = {}
    for event in read_journal(journal_path(path)):
        if event["event"] == "submitted":
            submitted[str(event["job_id"])] = (
                np.asarray(event["z"], float),
                int(event["iteration"]),
            )
        elif event["event"] == "finished" and event["job_id"] not in done:
            record.doe.append(DoeRow.from_event(event))
            done.add(str(event["job_id"]))
    record.pending = {k: v for k, v in submitted.items() if k not in done}
    return record


class StudyStore:
    """A study's store on disk: the journal for durability, the snapshot for reading.

    Thread-safe: a dispatcher thread may record results while the loop flushes.
    """

    def __init__(self, path: str | Path, record: StudyRecord) -> None:
        self.path = Path(path)
        self.record = record
        self.journal = Journal(journal_path(self.path))
        self.lock = threading.RLock()  # also taken by readers on other threads

    @classmethod
    def create(cls, path: str | Path, record: StudyRecord) -> StudyStore:
        path = Path(path)
        journal_path(path).unlink(missing_ok=True)
        store = cls(path, record)
        store.flush()
        return store

    @classmethod
    def resume(cls, path: str | Path) -> StudyStore:
        return cls(path, load_study(path))

    def submitted(self, job_id: str, z: NDArray[np.float64], iteration: int) -> None:
        self.submitted_many([(job_id, z, iteration)])

    def submitted_many(self, jobs: Sequence[tuple[str, NDArray[np.float64], int]]) -> None:
        """Journal jobs (job id, z, iteration) as submitted with one fsync (group commit)."""
        with self.lock:
            for job_id, z, iteration in jobs:
                self.record.pending[job_id] = (np.asarray(z, float), iteration)
            self.journal.append(
                *(
                    {
                        "event": "submitted",
                        "job_id": job_id,
                        "z": list(map(float, z)),
                        "iteration": iteration,
                    }
                    for job_id, z, iteration in jobs
                )
            )

    def finished(self, *rows: DoeRow) -> list[DoeRow]:
        """Durably record finished jobs (one fsync); returns the rows that were new.

        A job id already recorded is ignored: a late or duplicate result never
        enters the DoE twice.
        """
        with self.lock:
            done = self.record.finished_ids
            new = []
            for row in rows:
                if row.job_id not in done:
                    new.append(row)
                    done.add(row.job_id)
            self.journal.append(*(r.to_event() for r in new))
            for row in new:
                self.record.doe.append(row)
                self.record.pending.pop(row.job_id, None)
            return new

    def flush(self) -> None:
        with self.lock:
            write_snapshot(self.path, self.record)

    def close(self) -> None:
        with self.lock:
            self.flush()
            self.journal.close()
