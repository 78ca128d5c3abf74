"""``altraj bench store``: the store's cost per iteration against the iteration count.

A synthetic study of ``--iterations`` iterations is recorded through the real
:class:`~altraj.orchestrator.store.StudyStore`: the initial DoE, then per iteration
``--points`` finished rows (journaled, group commit) and an iteration record whose
trajectory has ``--steps`` accepted steps (t, states, z, std, dense output, band: the
arrays ``altraj study`` writes), followed by the timed ``store.commit_iterations()``,
what the loop pays after each iteration (the iteration's file, and now and then a
compaction of the snapshot; docs/store.md). At ``--checkpoints`` iteration counts the
same record is also written whole, in the same run, to a second file
(:func:`~altraj.orchestrator.store.write_snapshot` without iteration files: every
iteration rewritten, what each iteration cost before issue 15): the baseline. The
floor is the cost of the ``fsync`` calls a commit makes (two small files, the
directory after each) on the same disk. Reported per checkpoint: the median commit over the
iterations since the previous checkpoint (wall and process CPU time: the CPU part is
what load on a shared disk does not inflate) and the largest (a compaction), the whole
rewrite (median of ``--repeats``) and the ratio of the two medians.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from altraj.bench.timing import format_table, machine, machine_line, median_s
from altraj.common.errors import UserError
from altraj.orchestrator.iteration_files import fsync_dir
from altraj.orchestrator.store import (
    DoeRow,
    IterationRecord,
    StudyRecord,
    StudyStore,
    TrajectoryArrays,
    write_snapshot,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``altraj bench store``."""
    parser.add_argument("--iterations", type=int, default=400, help="iterations recorded")
    parser.add_argument("--points", type=int, default=4, help="finished rows per iteration")
    parser.add_argument("--initial", type=int, default=20, help="rows of the initial DoE")
    parser.add_argument("--steps", type=int, default=60, help="trajectory steps per iteration")
    parser.add_argument("--checkpoints", type=int, default=8, help="iteration counts compared")
    parser.add_argument("--repeats", type=int, default=3, help="whole rewrites per checkpoint")
    parser.add_argument("--dir", default=None, help="directory of the store (default: a temp dir)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _row(k: int, iteration: int, rng: np.random.Generator) -> DoeRow:
    z = rng.uniform([15e3, 4.0, -2.0, -5.0, 0.0, 0.0], [40e3, 12.0, 8.0, 5.0, 0.05, 3e3])
    return DoeRow(
        f"it{iteration:04d}-{k:02d}",
        z,
        rng.normal(size=4),
        iteration=iteration,
        worker=f"w-node{k % 8}-1",
        wall_s=float(rng.uniform(1, 20)),
        diagnostics={"residual": 1e-7},
    )


def _iteration(index: int, steps: int, n_calls: int, rng: np.random.Generator) -> IterationRecord:
    """An iteration record with the arrays and attributes ``altraj study`` stores."""
    traj = TrajectoryArrays(
        t=np.sort(rng.uniform(0, 300, steps)),
        states=rng.normal(size=(steps, 5)),
        z=rng.normal(size=(steps, 6)),
        std=rng.uniform(size=(steps, 4)),
        attrs={"status": "final_time", "message": "", "alt_mean_pct": 0.1, "band_width": 0.2},
        band_lo=rng.normal(size=(steps, 3)),
        band_hi=rng.normal(size=(steps, 3)),
        dense=rng.normal(size=(steps - 1, 5, 4)),
    )
    return IterationRecord(
        index, traj, rng.normal(size=(4, 6)), [f"it{index:04d}-{k:02d}" for k in range(4)],
        n_calls=n_calls, change=0.01, max_std=rng.uniform(size=4), fit_s=0.05, trajectory_s=0.01,
    )  # fmt: skip


def _write_and_fsync(probe: Path) -> None:
    """A 4 KiB file written and fsync'd, then its directory fsync'd."""
    with open(probe, "wb") as fh:
        fh.write(b"x" * 4096)
        fh.flush()
        os.fsync(fh.fileno())
    fsync_dir(probe.parent)


def fsync_floor_s(directory: Path, repeats: int = 20) -> float:
    """Median cost [s] of what a commit must make durable at least: two small files (the
    iteration's, the state) and their directory after each."""
    probe = directory / "fsync-probe"
    value = median_s(lambda: (_write_and_fsync(probe), _write_and_fsync(probe)), repeats)
    probe.unlink()
    return value


def measure(args: argparse.Namespace, directory: Path) -> dict[str, Any]:
    """Record the synthetic study; the figures described in the module docstring."""
    rng = np.random.default_rng(0)
    store = StudyStore.create(
        directory / "s.h5", StudyRecord(study="bench", strategy="gp", seed=0, config_json="{}")
    )
    store.finished(*(_row(k, 0, rng) for k in range(args.initial)))
    step = max(1, args.iterations // args.checkpoints)
    marks = sorted({min(args.iterations, step * (k + 1)) for k in range(args.checkpoints)})
    rows, window, cpu = [], [], []
    try:
        for i in range(args.iterations):
            store.finished(*(_row(k, i + 1, rng) for k in range(args.points)))
            store.record.iterations.append(_iteration(i, args.steps, len(store.record.doe), rng))
            start, start_cpu = time.perf_counter(), time.process_time()
            store.commit_iterations()  # what Study pays after each iteration
            window.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
            if i + 1 in marks:
                whole = median_s(
                    lambda: write_snapshot(directory / "whole.h5", store.record), args.repeats
                )
                commit = statistics.median(window)
                rows.append(
                    {
                        "iterations": i + 1,
                        "points": len(store.record.doe),
                        "commit_ms": commit * 1e3,
                        "commit_max_ms": max(window) * 1e3,
                        "commit_cpu_ms": statistics.median(cpu) * 1e3,
                        "whole_ms": whole * 1e3,
                        "ratio": whole / commit,
                    }
                )
                window, cpu = [], []
    finally:
        store.close()
    return {
        "machine": machine(),
        "directory": str(directory),
        "settings": {k: getattr(args, k) for k in ("points", "initial", "steps", "repeats")},
        "fsync_floor_ms": fsync_floor_s(directory) * 1e3,
        "checkpoints": rows,
    }


def run(args: argparse.Namespace) -> int:
    if min(args.iterations, args.points, args.steps - 1, args.checkpoints, args.repeats) < 1:
        raise UserError(
            "--iterations, --points, --checkpoints and --repeats must be >= 1, --steps >= 2"
        )
    if args.dir is not None and not Path(args.dir).is_dir():
        raise UserError(f"--dir {args.dir}: no such directory")
    with tempfile.TemporaryDirectory(prefix="altraj-bench-store-", dir=args.dir) as tmp:
        out = measure(args, Path(tmp))
    if args.json:
        print(json.dumps(out))
        return 0
    print(machine_line(out["machine"]))
    print(f"store in {out['directory']}; {out['settings']}")
    print(f"floor (the fsyncs of one commit): {out['fsync_floor_ms']:.2f} ms")
    headers = ["iterations", "points", "commit [ms]", "CPU", "max", "whole rewrite [ms]", "ratio"]
    table = [
        [r["iterations"], r["points"], f"{r['commit_ms']:.2f}", f"{r['commit_cpu_ms']:.2f}",
         f"{r['commit_max_ms']:.1f}", f"{r['whole_ms']:.1f}", f"{r['ratio']:.1f}"]
        for r in out["checkpoints"]
    ]  # fmt: skip
    print(format_table(headers, table))
    return 0
