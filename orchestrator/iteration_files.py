"""Write-once HDF5 files, one per recorded iteration: the store's per-iteration commit.

After each iteration the loop commits that iteration alone: its group (datasets and
attributes at the file's root) goes to ``<store>.iterations/SSSSSS-NNNN-XXXXXXXX.h5``
(``S`` a sequence number, never reused; ``N`` the iteration index; ``X`` random, so
that no other study's file has its name), then the record's resume state (the JSON
``StudyRecord.extra``) and that sequence number replace ``state.json`` in the same
directory: each written to ``.tmp``, ``fsync``'d, renamed, the directory ``fsync``'d.
The rename of ``state.json`` is the commit. That costs the same at iteration 5 and at
iteration 5000, and the resume state is on disk once, not once per iteration. The
snapshot ``<store>`` (DoE, attributes, the iterations as HDF5 external links to these
files) is rewritten only now and then (a compaction: :func:`compaction_due`) and at
the start and the end of a run; it records the last sequence number it includes
(``iterations_seq``). A reader applies the files after it up to the state's, in
sequence order (:func:`committed_after`): a file of index ``k`` replaces the
iterations from ``k`` on (an iteration redone after a resume), and takes the state's
``extra``. The DoE rows finished since the snapshot come from the journal, as they
always did (docs/store.md).

Crash safety: a kill before the state's rename leaves a ``.tmp`` or an iteration file
beyond the state's sequence number, which readers ignore and the next writer
deletes. A committed file is never rewritten.
"""

from __future__ import annotations

import io
import json
import os
import re
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Generic, TypeVar

import h5py

T = TypeVar("T")  # the recorded iteration (store.IterationRecord)
STATE = "state.json"  # the last commit: {"seq": S, "extra": StudyRecord.extra}
NAME = re.compile(r"^(\d{6,})-(\d{4,})-[0-9a-f]{8}\.h5$")
COMPACT_MIN = 16  # iterations committed before a compaction is considered
DUTY = 0.05  # compactions may take at most this fraction of the wall time between them


def iterations_dir(store: str | Path) -> Path:
    """The directory of a store's iteration files (``<store>.iterations``)."""
    store = Path(store)
    return store.with_name(store.name + ".iterations")


def linked_files(f: h5py.File) -> dict[int, str]:
    """Iteration index -> link target (relative to the snapshot's directory, i.e.
    ``<store name when written>.iterations/<file>``) of the iterations an open snapshot
    links to; an iteration stored inline (a store written before iteration files
    existed) is not in it. HDF5 follows these links for plain readers; altraj's reader
    opens ``<store>.iterations/<file>`` itself, so a renamed store (its companions
    renamed with it, as its journal must be) still reads whole."""
    if "iterations" not in f:
        return {}
    group = f["iterations"]
    links = {}
    for name in group:
        link = group.get(name, getlink=True)
        if isinstance(link, h5py.ExternalLink):
            links[int(name)] = link.filename
    return links


def _numbered(store: str | Path) -> list[tuple[int, int, Path]]:
    """(sequence number, iteration index, path) of every iteration file of ``store``."""
    directory = iterations_dir(store)
    if not directory.is_dir():
        return []
    found = []
    for path in directory.iterdir():
        match = NAME.match(path.name)
        if match:
            found.append((int(match[1]), int(match[2]), path))
    return sorted(found)


def read_state(store: str | Path) -> tuple[int, str] | None:
    """(sequence number, ``extra`` as JSON text) of the last commit, None before any.
    Raises ``ValueError`` on a damaged state (never written in place: a disk's doing)."""
    path = iterations_dir(store) / STATE
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    state = json.loads(text)
    if not isinstance(state, dict) or not isinstance(state.get("seq"), int):
        raise ValueError(f"{path}: not an iteration state")
    return state["seq"], json.dumps(state.get("extra", {}))


def committed_after(store: str | Path, seq: int, upto: int) -> list[tuple[int, int, Path]]:
    """(sequence number, iteration index, path) of the iteration files of ``store``
    committed after ``seq`` up to ``upto`` (the state's), in sequence order."""
    return [entry for entry in _numbered(store) if seq < entry[0] <= upto]


def fsync_dir(path: Path) -> None:
    """Make the entries (creations, renames, deletions) of directory ``path`` durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def compaction_due(since: int, at_last: int, since_s: float, last_s: float) -> bool:
    """Whether to rewrite the snapshot now: at least :data:`COMPACT_MIN` iterations
    committed since the last one, and either as many as it held (so the snapshot's total
    cost stays proportional to the study: O(1) per iteration amortised) or a wall time
    since it of at least ``1 / DUTY`` times its duration (slow studies: the snapshot a
    plain HDF5 reader sees stays recent at a bounded share of the run)."""
    return since >= COMPACT_MIN and (since >= at_last or since_s * DUTY >= last_s)


class IterationFiles(Generic[T]):
    """The iteration files of one store and which recorded iteration each one holds.

    ``write(group, iteration)`` fills an HDF5 group with one iteration. Iterations are
    compared by identity (``is``): an iteration record is immutable once recorded.
    """

    def __init__(self, store: str | Path, write: Callable[[h5py.Group, T], None]) -> None:
        self.store = Path(store)
        self.dir = iterations_dir(self.store)
        self._write = write
        self._files: dict[int, tuple[T, str]] = {}  # index -> (iteration, file name)
        self.seq = 0  # the last sequence number used

    def reset(self) -> None:
        """A new study at this path: delete every file an earlier one left."""
        if self.dir.is_dir():
            for path in self.dir.iterdir():
                path.unlink(missing_ok=True)
        self._files, self.seq = {}, 0

    def reopen(self, seq: int, committed: int) -> None:
        """An existing store (locked: no writer but us) whose snapshot includes files up
        to ``seq`` and whose state says ``committed``: continue after every number used
        and delete what a kill left (``.tmp`` files, iteration files never committed)."""
        numbered = _numbered(self.store)
        self.seq = max([seq, committed, *(s for s, _, _ in numbered)])
        for s, _, path in numbered:
            if s > max(seq, committed):
                path.unlink(missing_ok=True)
        if self.dir.is_dir():
            for path in self.dir.glob("*.tmp"):
                path.unlink(missing_ok=True)

    def adopt(self, index: int, iteration: T, name: str) -> None:
        """Declare that the file ``name`` (in :attr:`dir`) holds ``iteration``."""
        self._files[index] = (iteration, name)

    def target(self, name: str) -> str:
        """The link target of file ``name``, relative to the store's directory."""
        return f"{self.dir.name}/{name}"

    def commit(self, iteration: T, index: int, extra_json: str) -> str:
        """Write ``iteration``'s file, then the state (``extra_json``), durably; the
        iteration file's link target."""
        if not self.dir.is_dir():
            self.dir.mkdir()
            fsync_dir(self.store.parent)  # the directory's own entry, durable
        self.seq += 1
        name = f"{self.seq:06d}-{index:04d}-{secrets.token_hex(4)}.h5"
        buffer = io.BytesIO()  # as the snapshot: a full disk is an OSError, not an HDF5 crash
        with h5py.File(buffer, "w") as f:
            self._write(f, iteration)
        self._durably(name, buffer.getbuffer())
        state = f'{{"seq": {self.seq}, "extra": {extra_json}}}'  # extra_json: already JSON
        self._durably(STATE, state.encode())
        self._files[index] = (iteration, name)
        return self.target(name)

    def _durably(self, name: str, data: bytes | memoryview) -> None:
        """``data`` into ``dir/name`` (written as ``.tmp``, fsync'd, renamed, the directory
        fsync'd); on a failure the ``.tmp`` is removed and ``OSError`` raised."""
        path, tmp = self.dir / name, self.dir / (name + ".tmp")
        try:
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except OSError:
            tmp.unlink(missing_ok=True)
            raise
        fsync_dir(self.dir)

    def committed(self, index: int, iteration: T) -> bool:
        """Whether ``iteration`` is the one the file of ``index`` holds."""
        known = self._files.get(index)
        return known is not None and known[0] is iteration

    def links(self, iterations: list[tuple[int, T]], extra_json: str) -> dict[int, str]:
        """Link targets of the given (index, iteration) pairs, committing those not yet
        in a file (an iteration recorded without :meth:`commit`, or a store written
        before iteration files existed)."""
        return {
            index: self.target(self._files[index][1])
            if self.committed(index, iteration)
            else self.commit(iteration, index, extra_json)
            for index, iteration in iterations
        }
