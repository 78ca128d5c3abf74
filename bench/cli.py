"""``altraj bench NAME``: dispatch to one benchmark module (``add_arguments``/``run``)."""

from __future__ import annotations

import argparse

from altraj.orchestrator.cli import add_subcommands

BENCHMARKS: dict[str, tuple[str, str]] = {
    "model": ("altraj.bench.model", "microseconds per exact call and per trimmed RHS evaluation"),
    "engine": ("altraj.bench.engine", "combustor entry, ignition, choking, thrust on a reference"),
    "tolerance": ("altraj.bench.tolerance", "convergence of the direct reference with rtol/atol"),
    "decision": ("altraj.bench.decision", "refit + surrogate trajectory + selection vs DoE size"),
    "policies": ("altraj.bench.policies", "GP update policies: accuracy and update time"),
    "robustness": ("altraj.bench.robustness", "the paper's Sec. 4.4: strategies x initial DoEs"),
    "dispatch": ("altraj.bench.dispatch", "per-job overhead of the Zenoh protocol"),
    "speedup": ("altraj.bench.speedup", "wall time with a 1 s exact model and 1-8 workers"),
    "faults": ("altraj.bench.faults", "soak: repeated SIGKILLs of workers and the orchestrator"),
    "calibration": (
        "altraj.bench.calibration",
        "trajectory band: coverage, band vs stagnation stop",
    ),
    "load": ("altraj.bench.load", "64 workers x 10,000 short jobs on loopback"),
    "startup": ("altraj.bench.startup", "time from launching altraj study to its first iteration"),
    "store": ("altraj.bench.store", "store cost per iteration vs the iteration count"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="benchmark", required=True, metavar="NAME")
    add_subcommands(sub, BENCHMARKS, "_bench")


def run(args: argparse.Namespace) -> int:
    return int(args._bench(args) or 0)
