"""The study store: one HDF5 snapshot per study, its journal, its iteration files.

Layout (documented in docs/store.md)::

    /                      attrs: format, study, strategy, seed, config (JSON), written,
                           provenance (JSON: versions, git commit, config hash),
                           iterations_seq (the last iteration file included)
    /doe                   one row per finished job (ok or failed), in finishing order
        z (n,6) y (n,4; NaN when failed) job_id iteration attempt worker wall_s
        status ("ok"|"failed") failure_class message log_tail
        adapter (name version config-hash) diagnostics (JSON object per row)
    /iterations/NNNN       one group per iteration of the loop: an external link to
                           <file>.iterations/SSSSSS-NNNN-XXXXXXXX.h5 (inline in old stores)
        t (N,) states (N,5) z (N,6) std (N,4)  selected_z (k,6) selected_job_ids (k,)
        band_lo band_hi (N,3), when a trajectory band was computed (docs/band.md)
        attrs: n_calls, change, max_std (4,), fit_s, trajectory_s, status, message
    /stop                  attrs: reason, message (absent while running)
    /reference             t states z, attrs: rhs_evaluations, exact_calls, wall_s

Durability: every finished evaluation is first appended to ``<file>.journal``
(fsync'd, see :mod:`altraj.orchestrator.journal`); each iteration is committed to a
write-once file of its own with the resume state
(:mod:`altraj.orchestrator.iteration_files`); the snapshot is rewritten atomically
(temporary file, fsync, rename) at the start and the end of a run and now and then as
a compaction. A kill at any moment leaves the previous snapshot readable, every
committed iteration in its file and every evaluation in the journal.
:func:`load_study` merges the three.
"""

from __future__ import annotations

import atexit
import fcntl
import io
import json
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import h5py
import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y, N_Z
from altraj.common.errors import UserError
from altraj.orchestrator.iteration_files import (
    IterationFiles,
    committed_after,
    compaction_due,
    fsync_dir,
    iterations_dir,
    linked_files,
    read_state,
)
from altraj.orchestrator.journal import Journal, JournalError, read_journal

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
    adapter: str = ""  # "name version config-hash" of the adapter that computed it
    diagnostics: dict[str, Any] = field(default_factory=dict)  # extra keys (JSON-able)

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
            "adapter": self.adapter,
            "diagnostics": self.diagnostics,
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
            adapter=str(e.get("adapter", "")),
            diagnostics=dict(e.get("diagnostics") or {}),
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
    # job id -> {lease token: worker id} of the pending jobs' leases (journal only)
    leases: dict[str, dict[str, str]] = field(default_factory=dict)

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
    group.create_dataset("adapter", data=[r.adapter for r in rows], dtype=_STR)
    diagnostics = [json.dumps(r.diagnostics, allow_nan=False) for r in rows]
    group.create_dataset("diagnostics", data=diagnostics, dtype=_STR)


def _read_doe(group: h5py.Group) -> list[DoeRow]:
    def strings(name: str) -> list[str]:
        return [s.decode() if isinstance(s, bytes) else str(s) for s in group[name][()]]

    z, y = group["z"][()], group["y"][()]
    ids, workers, status = strings("job_id"), strings("worker"), strings("status")
    classes, messages, tails = strings("failure_class"), strings("message"), strings("log_tail")
    n = len(ids)  # stores written before these columns existed have none
    adapters = strings("adapter") if "adapter" in group else [""] * n
    diagnostics = strings("diagnostics") if "diagnostics" in group else ["{}"] * n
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
            adapter=adapters[i],
            diagnostics=json.loads(diagnostics[i]),
        )
        for i in range(len(ids))
    ]


def write_snapshot(
    path: str | Path, record: StudyRecord, files: IterationFiles | None = None
) -> None:
    """Write the study to ``path`` atomically (temporary file, fsync, rename): whole, or,
    with ``files``, the iterations as links to their write-once files (those not yet in
    one are committed first; :mod:`altraj.orchestrator.iteration_files`).

    A failure (disk full, quota, permissions) removes the temporary file, leaves the
    previous snapshot as it was and raises :class:`StoreError` in one line (the journal
    still holds every result: nothing is lost)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        links = {}
        if files is not None:
            pairs = [(it.index, it) for it in record.iterations]
            links = files.links(pairs, json.dumps(record.extra))
        _write_snapshot_file(tmp, record, links, 0 if files is None else files.seq)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise StoreError(
            f"cannot write the snapshot {path}: {exc.strerror or exc}; the previous "
            "snapshot and the journal are intact (--resume recovers every result)"
        ) from None
    fsync_dir(path.parent)


def write_iteration(group: h5py.Group, it: IterationRecord) -> None:
    """One iteration into an HDF5 group (inline in a snapshot, or an iteration file's root)."""
    write_trajectory(group, it.trajectory)
    group.create_dataset("selected_z", data=np.asarray(it.selected_z).reshape(-1, N_Z))
    group.create_dataset("selected_job_ids", data=it.selected_job_ids, dtype=_STR)
    group.attrs.update(
        {
            "index": it.index,
            "n_calls": it.n_calls,
            "change": it.change,
            "max_std": np.asarray(it.max_std, dtype=float),
            "fit_s": it.fit_s,
            "trajectory_s": it.trajectory_s,
        }
    )


def _read_iteration(g: h5py.Group) -> IterationRecord:
    return IterationRecord(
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


def _write_snapshot_file(tmp: Path, record: StudyRecord, links: dict[int, str], seq: int) -> None:
    """The snapshot's content into ``tmp``, fsync'd; the iterations in ``links`` (index ->
    file, :mod:`altraj.orchestrator.iteration_files`) as external links, the others
    inline; ``seq``, the last iteration file it includes. HDF5 writes into memory first
    and the bytes go to disk with plain writes: a full disk is then an ``OSError`` here,
    not a failure inside the HDF5 library (which crashes the process on close)."""
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as f:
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
                "iterations_seq": seq,
            }
        )
        _write_doe(f.create_group("doe"), record.doe)
        iterations = f.create_group("iterations")
        for it in record.iterations:
            name = f"{it.index:04d}"
            if it.index in links:
                iterations[name] = h5py.ExternalLink(links[it.index], "/")
            else:
                write_iteration(iterations.create_group(name), it)
        if record.stop_reason:
            stop = f.create_group("stop")
            stop.attrs.update({"reason": record.stop_reason, "message": record.stop_message})
        if record.reference is not None:
            write_trajectory(f.create_group("reference"), record.reference)
    with open(tmp, "wb") as fh:
        fh.write(buffer.getbuffer())
        fh.flush()
        os.fsync(fh.fileno())


@dataclass
class _OnDisk:
    """A store as read: its record (snapshot and committed iteration files, no journal),
    the snapshot's last iteration file, the last committed one, and the file (name in
    ``<store>.iterations``) holding each iteration."""

    record: StudyRecord
    seq: int
    committed: int
    files: dict[int, str]


def read_snapshot(path: str | Path) -> StudyRecord:
    """The store without its journal: the snapshot written by :func:`write_snapshot` and
    the iterations committed after it (:mod:`altraj.orchestrator.iteration_files`)."""
    return _read_store(Path(path)).record


def _read_store(path: Path) -> _OnDisk:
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
        seq = int(f.attrs.get("iterations_seq", 0))  # 0: written before iteration files
        links = linked_files(f)
        for name in sorted(f["iterations"]):
            if int(name) in links:  # in its file: <store>.iterations/<file> (renamed stores)
                record.iterations.append(_read_iteration_file(path, links[int(name)]))
            else:  # inline (a store written before iteration files existed)
                record.iterations.append(_read_iteration(f["iterations"][name]))
        if "stop" in f:
            record.stop_reason = _plain(f["stop"].attrs["reason"])
            record.stop_message = _plain(f["stop"].attrs["message"])
        if "reference" in f:
            record.reference = read_trajectory(f["reference"])
    files = {index: Path(target).name for index, target in links.items()}
    try:
        state = read_state(path)
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path}: the iteration state cannot be read: {exc}") from None
    committed = seq if state is None else state[0]
    if committed > seq and state is not None:
        for _, index, file in committed_after(path, seq, committed):
            it = _read_iteration_file(path, file.name)
            record.iterations = [i for i in record.iterations if i.index < index] + [it]
            files[index] = file.name
        record.extra = json.loads(state[1])
    return _OnDisk(record, seq, committed, files)


def _read_iteration_file(store: Path, target: str) -> IterationRecord:
    """The iteration in ``<store>.iterations/<name of target>``."""
    file = iterations_dir(store) / Path(target).name
    try:
        with h5py.File(file, "r") as g:
            return _read_iteration(g)
    except (KeyError, OSError):
        raise StoreError(
            f"{store}: {file} cannot be read; a store is its file, its journal and the "
            f"directory {iterations_dir(store).name}/ (copy, move or rename them together)"
        ) from None


def journal_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".journal")


def load_study(path: str | Path) -> StudyRecord:
    """The snapshot merged with its journal: every finished job exactly once, and the
    jobs submitted but not finished (to be re-submitted on resume)."""
    return _load(Path(path)).record


def _load(path: Path) -> _OnDisk:
    stored = _read_store(path)
    record = stored.record
    done = record.finished_ids
    submitted: dict[str, tuple[NDArray[np.float64], int]] = {}
    leases: dict[str, dict[str, str]] = {}
    journal = journal_path(path)
    for number, event in enumerate(read_journal(journal, strict=True), start=1):
        try:
            kind = event["event"]
            if kind not in ("submitted", "leased", "finished"):
                continue  # an event kind of a later version: not ours to judge
            job_id = str(event["job_id"])
            if kind == "submitted":
                z = np.asarray(event["z"], float).reshape(N_Z)
                submitted[job_id] = (z, int(event["iteration"]))
            elif kind == "leased":
                leases.setdefault(job_id, {})[str(event["lease_id"])] = str(event["worker_id"])
            elif kind == "finished" and job_id not in done:
                row = DoeRow.from_event(event)
                row.z = row.z.reshape(N_Z)
                if row.y is not None:
                    row.y = row.y.reshape(N_Y)
                record.doe.append(row)
                done.add(job_id)
        except (KeyError, TypeError, ValueError) as exc:
            raise JournalError(
                f"{journal} line {number} is damaged ({type(exc).__name__}: {exc}): it may "
                "hold an acknowledged result; repair or delete that line, then resume again "
                "(nothing was changed)"
            ) from None
    record.pending = {k: v for k, v in submitted.items() if k not in done}
    record.leases = {k: v for k, v in leases.items() if k in record.pending}
    return stored


def lock_path(path: str | Path) -> Path:
    """The lock file next to a store (``<store>.lock``)."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


class StoreLock:
    """An exclusive OS lock (``fcntl.flock``) on ``<store>.lock``: one process per store.

    Taken without waiting: a store in use raises :class:`StoreError` at once. The
    kernel releases it when the process dies (even by SIGKILL), so a crash never leaves
    a store locked. :meth:`release` deletes the lock file while still holding the lock;
    :meth:`acquire` re-checks that the file it locked is still the one on disk.
    """

    _held: ClassVar[dict[Path, int]] = {}  # lock files this process holds -> fd (flock is per fd)

    def __init__(self, store: str | Path) -> None:
        self.path = lock_path(store)
        self._fd = -1

    def acquire(self) -> StoreLock:
        key = self.path.resolve()
        if key in StoreLock._held:  # this process already holds it (an abandoned store
            return self  # object, e.g. a simulated crash in a test): one process, no race
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise StoreError(f"cannot lock the store: {self.path}: {exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise StoreError(
                    f"{self.path.with_suffix('')} is in use by another process (pid {holder}, "
                    f"lock {self.path}): one orchestrator per store"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # released and deleted by its owner meanwhile: lock the new one
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        StoreLock._held[key] = fd
        atexit.register(self.release)  # whatever ends the process short of a SIGKILL
        return self

    def release(self) -> None:
        if self._fd >= 0:
            StoreLock._held.pop(self.path.resolve(), None)
            self.path.unlink(missing_ok=True)
            os.close(self._fd)
            self._fd = -1


class StudyStore:
    """A study's store on disk: the journal for durability, the snapshot for reading.

    Thread-safe: a dispatcher thread may record results while the loop flushes.
    """

    def __init__(
        self, path: str | Path, record: StudyRecord, os_lock: StoreLock | None = None
    ) -> None:
        self.path = Path(path)
        self.record = record
        self.os_lock = os_lock  # held until close(): no second process on this store
        self.journal = Journal(journal_path(self.path))
        self.lock = threading.RLock()  # also taken by readers on other threads
        self.files = IterationFiles(self.path, write_iteration)  # one per iteration
        self._compacted = (len(record.iterations), 0.0, time.monotonic())  # (its, s, when)

    @classmethod
    def create(cls, path: str | Path, record: StudyRecord) -> StudyStore:
        """A new store (locked); a failure leaves no file behind and says why in one line."""
        path = Path(path)
        if not path.parent.is_dir():
            raise StoreError(f"cannot create the store {path}: no such directory {path.parent}")
        os_lock = StoreLock(path).acquire()
        try:
            journal_path(path).unlink(missing_ok=True)
            store = cls(path, record, os_lock)
            store.files.reset()
            store.flush()
        except (OSError, StoreError) as exc:
            journal_path(path).unlink(missing_ok=True)
            os_lock.release()
            reason = exc if isinstance(exc, StoreError) else exc.strerror
            raise StoreError(f"cannot create the store {path}: {reason}") from None
        return store

    @classmethod
    def resume(cls, path: str | Path) -> StudyStore:
        """The store at ``path`` (locked), its journal merged."""
        os_lock = StoreLock(path).acquire()
        try:
            stored = _load(Path(path))
            store = cls(path, stored.record, os_lock)
            store.files.reopen(stored.seq, stored.committed)
        except BaseException:
            os_lock.release()
            raise
        for it in store.record.iterations:
            if it.index in stored.files:
                store.files.adopt(it.index, it, stored.files[it.index])
        return store

    def leased_many(self, leases: Sequence[tuple[str, str, str]]) -> None:
        """Journal leases (job id, lease token, worker id) with one fsync (group commit),
        so that, after a restart, their results are still recognised."""
        with self.lock:
            for job_id, lease_id, worker_id in leases:
                self.record.leases.setdefault(job_id, {})[lease_id] = worker_id
            self.journal.append(
                *(
                    {"event": "leased", "job_id": j, "lease_id": lease, "worker_id": w}
                    for j, lease, w in leases
                )
            )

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
                self.record.leases.pop(row.job_id, None)
            return new

    def flush(self) -> None:
        """Rewrite the snapshot (everything recorded so far; iterations as links to their
        files): at the start and the end of a run, and as a compaction."""
        with self.lock:
            start = time.monotonic()
            write_snapshot(self.path, self.record, self.files)
            now = time.monotonic()
            self._compacted = (len(self.record.iterations), now - start, now)

    def commit_iterations(self) -> None:
        """Durably record the iterations appended since the last call, each in a file of
        its own with the record's resume state (a cost that does not grow with the
        study), and rewrite the snapshot when a compaction is due (docs/store.md)."""
        with self.lock:
            fresh = []
            for it in reversed(self.record.iterations):
                if self.files.committed(it.index, it):
                    break
                fresh.append(it)
            extra = json.dumps(self.record.extra)
            try:
                for it in reversed(fresh):
                    self.files.commit(it, it.index, extra)
            except OSError as exc:
                raise StoreError(
                    f"cannot write the snapshot of an iteration in {self.files.dir}: "
                    f"{exc.strerror or exc}; the previous snapshot and the journal are intact "
                    "(--resume recovers every result)"
                ) from None
            at_last, last_s, when = self._compacted
            since = len(self.record.iterations) - at_last
            if compaction_due(since, at_last, time.monotonic() - when, last_s):
                self.flush()

    def close(self) -> None:
        with self.lock:
            try:
                self.flush()
            finally:
                self.journal.close()
                if self.os_lock is not None:
                    self.os_lock.release()
