"""The store under misuse (issue 13, items 6-8 and 10): one orchestrator per store, a
resume that checks what it continues, a damaged journal never dropped silently, and
bad inputs that end in one line (exit 2) without leaving a file behind.

Real ``altraj`` processes throughout; the disk-full case runs ``altraj study`` under a
file-size limit (``RLIMIT_FSIZE``: writes past it fail with EFBIG, as on a full disk).
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import time
from pathlib import Path

import pytest
from fault_cluster import FaultCluster
from zenoh_cluster import free_endpoint, wait_for

from altraj.common.keys import StudyKeys
from altraj.common.messages import Control
from altraj.common.processes import altraj_command
from altraj.orchestrator.journal import read_journal
from altraj.orchestrator.store import journal_path, load_study, lock_path

pytestmark = pytest.mark.zenoh


def _run(*args: str, timeout: float = 60.0, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        altraj_command(*args), capture_output=True, text=True, timeout=timeout, **kw
    )


def _one_line_error(proc: subprocess.CompletedProcess[str], *words: str) -> None:
    """Exit 2, one error line on stderr naming ``words``, no traceback."""
    lines = [line for line in proc.stderr.splitlines() if "error" in line]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    for word in words:
        assert word in lines[0], proc.stderr


def _short_study(folder: Path) -> str:
    """A short study's TOML (10-point DoE, 20 s of flight): its path."""
    path = folder / "short.toml"
    path.write_text(
        "[stop]\nbudget = 12\n[integrator]\nt_final_s = 20\n[infill]\ninitial_points = 10\n",
        encoding="utf-8",
    )
    return str(path)


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def test_a_second_orchestrator_on_a_store_in_use_exits_2_within_5_s(
    faults: FaultCluster,
) -> None:
    """The acceptance case: a running orchestrator (no workers yet) holds its store; a
    second one on it (``--resume``, another port) exits 2 in one line within 5 s; the
    journal is untouched; the first one goes on and completes."""
    faults.configure(budget=10, initial_points=6)
    faults.start_study()
    faults.ask(faults.open_client(), StudyKeys(faults.study).status, b"")  # it serves
    assert lock_path(faults.store).exists()
    # The first orchestrator journals its initial design once it serves (under load,
    # after the status answer): take the journal only when that is on disk.
    journal = journal_path(faults.store)
    wait_for(
        lambda: sum(e["event"] == "submitted" for e in read_journal(journal)) == 6,
        30.0,
        "the initial design journaled",
    )
    before = journal.read_bytes()
    start = time.monotonic()
    second = _run(
        "orchestrator", "--study", faults.study, "--out", str(faults.store), "--resume",
        "--listen", free_endpoint(), "--quiet",
    )  # fmt: skip
    assert time.monotonic() - start < 5.0
    _one_line_error(second, "in use", "one orchestrator per store")
    assert journal_path(faults.store).read_bytes() == before
    faults.start_model_worker("w0", cost_s=0.02)
    assert faults.finish()["exact_calls"] == 10
    assert not lock_path(faults.store).exists()  # released at exit


def test_resume_refuses_another_study_and_a_new_config(faults: FaultCluster) -> None:
    """``--resume`` of a store that holds another study, or with a (changed) --config:
    one line, exit 2, nothing changed."""
    faults.configure(budget=8, initial_points=6)
    faults.start_study()
    session, keys = faults.open_client(), StudyKeys(faults.study)
    faults.ask(session, keys.control, Control(command="stop").encode())
    assert faults.finish()["stop_reason"] == "stopped"
    out = faults.store
    before = {p: p.read_bytes() for p in (out, journal_path(out))}
    other = _run("orchestrator", "--study", "beta", "--out", str(out), "--resume")
    _one_line_error(other, f"holds study '{faults.study}'", "beta")
    changed = _run(
        "orchestrator", "--study", faults.study, "--out", str(out), "--resume",
        "--config", str(faults.config_path),
    )  # fmt: skip
    _one_line_error(changed, "cannot be combined with --resume")
    assert {p: p.read_bytes() for p in before} == before


def test_a_damaged_journal_line_stops_the_resume_naming_it(tmp_path: Path) -> None:
    """A garbled line in the middle of the journal, and a well-formed line of the wrong
    types: the resume stops with one line naming the line number; the journal is left
    as it was (no result dropped); a torn LAST line is still just a kill's leftover."""
    out = tmp_path / "j.h5"
    created = _run("study", "--config", _short_study(tmp_path), "--out", str(out), "--quiet")
    assert created.returncode == 0, created.stderr
    journal = journal_path(out)
    lines = journal.read_bytes().splitlines(keepends=True)
    for damage, number in ((b'{"event": "fini\n', 3), (b'{"event":"finished","job_id":1}\n', 4)):
        broken = [*lines[: number - 1], damage, *lines[number - 1 :]]
        journal.write_bytes(b"".join(broken))
        proc = _run("study", "--out", str(out), "--resume", "--budget", "14", "--quiet")
        _one_line_error(proc, f"line {number}", "damaged")
        assert journal.read_bytes() == b"".join(broken)
    journal.write_bytes(b"".join(lines) + b'{"event": "fin')  # torn tail: recovered
    assert len(load_study(out).doe) >= 10


def test_bad_inputs_end_in_one_line_and_leave_no_file(tmp_path: Path) -> None:
    """Missing and read-only store folders, ``--seed -1``, an adapter spec that names a
    non-factory, and a start whose port is taken: one line each, exit 2, and no store
    (nor journal, lock or .tmp) left behind, so the corrected command is not refused."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    taken = free_endpoint()
    cases = [
        (("study", "--out", str(tmp_path / "no" / "s.h5")), "no such directory"),
        (("study", "--seed", "-1", "--out", str(tmp_path / "s.h5")), "seed"),
        (("worker", "--study", "x", "--adapter", "os:getcwd"), "os:getcwd"),
    ]
    if os.getuid() != 0:  # root writes into a read-only folder anyway
        cases.append((("study", "--out", str(ro / "s.h5")), "ermission denied"))
    for args, words in cases:
        _one_line_error(_run(*args), words)
    with subprocess.Popen(
        altraj_command(
            "orchestrator", "--study", "p", "--out", str(tmp_path / "p1.h5"), "--listen", taken
        ),
        stderr=subprocess.DEVNULL,
    ) as holder:  # fmt: skip
        try:
            while not journal_path(tmp_path / "p1.h5").exists():
                assert holder.poll() is None
                time.sleep(0.1)
            clash = _run("orchestrator", "--study", "p", "--out", str(tmp_path / "p2.h5"),
                         "--listen", taken)  # fmt: skip
            _one_line_error(clash, "cannot open Zenoh router session")
        finally:
            holder.kill()
    leftovers = _files(tmp_path) - {"ro", "p1.h5", "p1.h5.journal", "p1.h5.lock"}
    assert leftovers <= {"reference-cache"} | {n for n in leftovers if n.startswith("reference")}
    assert not any(n.startswith("p2") or n.startswith("s.h5") for n in _files(tmp_path))


def test_disk_full_at_a_snapshot_is_one_line_and_leaves_no_tmp(tmp_path: Path) -> None:
    """A file-size limit that the first iteration's snapshot exceeds: ``altraj study``
    exits 2 in one line, no ``.tmp`` is left, and the journal kept every result, so the
    resume without the limit completes with them all."""
    out = tmp_path / "d.h5"
    config = _short_study(tmp_path)
    assert _run("reference", "--config", config, "--out", str(tmp_path / "ref.h5")).returncode == 0

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))

    args = ("study", "--out", str(out), "--budget", "14", "--quiet")
    full = _run(*args, "--config", config, "--reference", str(tmp_path / "ref.h5"),
                preexec_fn=limited)  # fmt: skip
    _one_line_error(full, "cannot write the snapshot", "journal")
    assert not out.with_name(out.name + ".tmp").exists()
    done = {r.job_id for r in load_study(out).doe}
    assert len(done) >= 10  # the initial DoE, durable in the journal
    resumed = _run(*args[:3], "--resume", "--reference", str(tmp_path / "ref.h5"), "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert done <= {r.job_id for r in load_study(out).doe}
