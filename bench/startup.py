"""``altraj bench startup``: how long ``altraj study`` takes to reach its first iteration.

Each repeat launches ``altraj study --out <tmp>/s.h5 --force --budget B`` (the example
ascent, its reference cached by one warm-up run first) in a fresh interpreter and
takes the wall time from the launch to the first iteration row on stderr (the
initial DoE evaluated, the first fit and surrogate trajectory done; the process is
then killed). In the same rounds: the time a fresh interpreter takes to import the
study loop (``altraj.orchestrator.study``), and to run ``altraj study --help``.
Once, ``python -X importtime`` of the loop: the cumulative import time of the heavy
packages it pulls in. Medians over ``--repeats`` rounds.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from altraj.bench.timing import machine, machine_line
from altraj.common.errors import UserError
from altraj.common.processes import python_command

FIRST_ROW = re.compile(rb"^\s*0\s+\[")  # iteration 0 of the progress table
HEAVY = (
    "numpy",
    "scipy.linalg",
    "scipy.optimize",
    "scipy.spatial",
    "scipy.special",
    "pydantic",
    "h5py",
    "zenoh",
    "matplotlib",
)
TIMEOUT_S = 300.0
IMPORT_LOOP = (
    "import time; t = time.perf_counter(); import altraj.orchestrator.study; "
    "print(time.perf_counter() - t)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``altraj bench startup``."""
    parser.add_argument("--repeats", type=int, default=5, help="rounds (median reported)")
    parser.add_argument("--budget", type=int, default=40, help="budget of the launched study")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def first_iteration_s(out: Path, budget: int) -> float:
    """Seconds from launching ``altraj study`` to its first iteration row."""
    cmd = python_command("-m", "altraj.orchestrator.cli", "study", "--out", str(out))
    cmd += ["--force", "--budget", str(budget)]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.stderr is not None
    deadline = threading.Timer(TIMEOUT_S, proc.kill)  # also ends a child that prints nothing
    deadline.start()
    try:
        for line in proc.stderr:
            if FIRST_ROW.match(line):
                return time.perf_counter() - start
        raise RuntimeError(f"no first iteration row within {TIMEOUT_S:g} s from {' '.join(cmd)}")
    finally:
        deadline.cancel()
        proc.kill()
        proc.wait()


def _wall_s(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, timeout=TIMEOUT_S)
    return time.perf_counter() - start


def _import_s() -> float:
    done = subprocess.run(
        python_command("-c", IMPORT_LOOP), check=True, capture_output=True, text=True
    )
    return float(done.stdout)


def heavy_imports_ms() -> dict[str, float]:
    """Cumulative ``-X importtime`` of the heavy packages the study loop imports [ms]."""
    done = subprocess.run(
        python_command("-X", "importtime", "-c", "import altraj.orchestrator.study"),
        check=True,
        capture_output=True,
        text=True,
    )
    out = {}
    for line in done.stderr.splitlines():
        parts = [p.strip() for p in line.removeprefix("import time:").split("|")]
        if len(parts) == 3 and parts[2] in HEAVY:
            out[parts[2]] = int(parts[1]) / 1e3
    return out


def measure(repeats: int, budget: int) -> dict[str, Any]:
    """The start-up figures (see the module docstring)."""
    rounds: dict[str, list[float]] = {"first_iteration_s": [], "import_s": [], "help_s": []}
    help_cmd = python_command("-m", "altraj.orchestrator.cli", "study", "--help")
    with tempfile.TemporaryDirectory(prefix="altraj-startup-") as tmp:
        out = Path(tmp) / "s.h5"
        first_iteration_s(out, budget)  # warm-up: the reference is computed and cached
        for _ in range(repeats):
            rounds["first_iteration_s"].append(first_iteration_s(out, budget))
            rounds["import_s"].append(_import_s())
            rounds["help_s"].append(_wall_s(help_cmd))
    return {
        "machine": machine(),
        "repeats": repeats,
        **{k: statistics.median(v) for k, v in rounds.items()},
        "rounds": rounds,
        "heavy_imports_ms": heavy_imports_ms(),
    }


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1 or args.budget < 21:
        raise UserError(
            f"--repeats must be >= 1 and --budget >= 21, got {args.repeats}, {args.budget}"
        )
    out = measure(args.repeats, args.budget)
    if args.json:
        print(json.dumps(out))
        return 0
    print(machine_line(out["machine"]))
    for key in ("first_iteration_s", "import_s", "help_s"):
        runs = ", ".join(f"{v:.3f}" for v in out["rounds"][key])
        print(f"{key:18s} median {out[key]:.3f} s  ({runs})")
    heavy = ", ".join(f"{k} {v:.0f}" for k, v in out["heavy_imports_ms"].items())
    print(f"heavy imports of the loop (-X importtime, cumulative ms): {heavy}")
    return 0
