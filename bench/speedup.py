"""``altraj bench speedup``: wall time of the example ascent with a costly exact model.

The direct sequential estimate is the reference trajectory's exact calls times
``--cost`` (RK45 with the exact model, one call after the other). Against it,
the active-learning study in ``sync`` and ``async`` mode with each of
``--workers`` worker processes, each run to the default stopping rule: wall
time, exact calls, iterations, error vs the reference, speedup.

Each run is a child process (``python -m altraj.bench.speedup --one ...``) set up like
``altraj run``: its workers (``altraj worker --cost``) start first, then the
orchestrator (:func:`altraj.orchestrator.service.serve_study`) opens an embedded router
on 127.0.0.1 and a free port (never fork after ``zenoh.open``). The wall time
is counted from the moment every worker is connected to the study's end; the
wait for the connections is reported apart. Next to it: the loop's time not waiting
for a result (``loop_s``), the idle worker-seconds by what the loop was doing
(:mod:`altraj.bench.pool_use`), the points and idle slots per iteration, and the
1-min load average at the run's start and end.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from altraj.bench.options import comma_list
from altraj.bench.pool_use import PHASES, PoolSampler, WaitTimer, idle_breakdown
from altraj.bench.timing import machine
from altraj.common.errors import UserError
from altraj.common.processes import python_command

MODES = ("sync", "sync-multi", "async")
"""``sync-multi``: sync with ``infill.points_per_iteration`` = the worker count."""
CONNECT_TIMEOUT_S = 120.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``altraj bench speedup``."""
    parser.add_argument("--config", metavar="FILE", help="study TOML (default: the example ascent)")
    parser.add_argument("--cost", type=float, default=1.0, help="seconds per exact call")
    parser.add_argument("--workers", default="1,2,4,8", metavar="N,N", help="worker counts")
    parser.add_argument(
        "--modes",
        default="sync,async",
        metavar="M,M",
        help="sync (the paper's 1-4 points per iteration), sync-multi (as many as workers), async",
    )
    parser.add_argument("--budget", type=int, help="override the study's call budget")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    """Reference estimate, then every (workers, mode) run; print the table."""
    from altraj.orchestrator.reference import compute_reference, save_reference

    if not args.cost >= 0:
        raise UserError(f"--cost must be >= 0 seconds, got {args.cost}")
    workers = [int(n) for n in comma_list(args.workers, "--workers")]
    modes = comma_list(args.modes, "--modes")
    if any(n < 1 for n in workers) or any(m not in MODES for m in modes):
        raise UserError(f"--workers takes counts >= 1, --modes takes {', '.join(MODES)}")
    config = _config(args.config, None, args.budget)
    reference = compute_reference(config)
    direct_s = reference.exact_calls * args.cost
    _say(f"direct sequential RK45: {reference.exact_calls} exact calls = {direct_s:.0f} s")
    rows = []
    with tempfile.TemporaryDirectory(prefix="altraj-speedup-") as tmp:
        save_reference(Path(tmp) / "reference.h5", reference, config)
        for n in workers:
            for mode in modes:
                _say(f"{mode} with {n} workers, {args.cost:g} s per call ...")
                row = _child_run(args, n, mode, Path(tmp))
                row["speedup"] = direct_s / row["wall_s"] if row["wall_s"] > 0 else None
                row["ideal_s"] = ideal_s(row, args.cost)
                row["over_ideal"] = row["wall_s"] / row["ideal_s"] if row["ideal_s"] > 0 else None
                _say(_row_line(row))
                rows.append(row)
    out = {
        "machine": machine(),
        "cost_s": args.cost,
        "reference_calls": reference.exact_calls,
        "direct_s": direct_s,
        "runs": rows,
        "async_over_sync": _async_gain(rows),
    }
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        _print_table(out)
    return 0


def ideal_s(row: dict[str, Any], cost_s: float) -> float:
    """The run's ideal wall time [s]: its exact calls spread evenly over the workers,
    plus its decisions (refit + trajectory, on the loop): calls / workers x cost +
    decisions. Not a floor: a decision overlaps the jobs in flight, and the loop does
    more than refit and fly (``loop_s``: selection, journaling, the snapshot)."""
    return row["exact_calls"] / row["workers"] * cost_s + row["decision_s"]


def _config(
    path: str | None, mode: str | None, budget: int | None, workers: int | None = None
) -> Any:
    """The study config with optional mode and budget overrides (``sync-multi``: sync
    with ``workers`` points per iteration)."""
    from altraj.orchestrator.config import load_config, parse_config

    data = load_config(path).model_dump(mode="json")
    if mode == "sync-multi":
        data["infill"].update(mode="sync", points_per_iteration=workers or 1)
    elif mode is not None:
        data["infill"]["mode"] = mode
    if budget is not None:
        data["stop"]["budget"] = budget
    return parse_config(data, "bench speedup")


def _say(line: str) -> None:
    print(f"bench speedup: {line}", file=sys.stderr, flush=True)


def _row_line(row: dict[str, Any]) -> str:
    err = row["error_vs_reference"] or {}
    return (
        f"{row['mode']:5s} {row['workers']} workers: {row['wall_s']:.1f} s, "
        f"{row['exact_calls']} calls, {row['iterations']} iterations "
        f"({row['decision_s']:.1f} s refit + trajectory, {row['loop_s']:.1f} s loop), "
        f"stop {row['stop_reason']}, load {row['load_start']:.1f}-{row['load_end']:.1f}, "
        f"err h {err.get('alt_mean_pct', float('nan')):.3f}% "
        f"M {err.get('mach_mean_pct', float('nan')):.3f}%, speedup {row['speedup']:.1f}x, "
        f"{row['over_ideal']:.2f}x the ideal {row['ideal_s']:.1f} s, "
        f"below 0.01 % after {_seconds(row['time_to_accuracy_s'].get('0.01'))}, "
        f"idle worker-s {_idle_line(row['idle_worker_s'])}"
    )


def _idle_line(idle: dict[str, float]) -> str:
    return " / ".join(f"{phase} {idle[phase]:.1f}" for phase in PHASES)


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f} s"


def _async_gain(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Per worker count: sync wall time / async wall time."""
    walls = {(r["workers"], r["mode"]): r["wall_s"] for r in rows}
    return {
        str(n): walls[(n, "sync")] / walls[(n, "async")]
        for n, mode in walls
        if mode == "sync" and (n, "async") in walls
    }


def _child_run(args: argparse.Namespace, workers: int, mode: str, tmp: Path) -> dict[str, Any]:
    cmd = python_command("-m", "altraj.bench.speedup", "--one", "--mode", mode, "--tmp", str(tmp))
    cmd += ["--workers", str(workers), "--cost", repr(args.cost)]
    cmd += ["--config", args.config] if args.config else []
    cmd += ["--budget", str(args.budget)] if args.budget is not None else []
    done = subprocess.run(cmd, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"bench speedup: the {mode} run with {workers} workers failed")
    return json.loads(done.stdout.decode().strip().splitlines()[-1])


def _print_table(out: dict[str, Any]) -> None:
    m = out["machine"]
    print(f"altraj bench speedup  {m['date']}  {m['cpus']} CPUs  cost {out['cost_s']:g} s/call")
    print(f"direct sequential: {out['reference_calls']} calls, {out['direct_s']:.0f} s")
    print(
        f"{'mode':10s} {'workers':>7s} {'wall s':>8s} {'calls':>6s} {'iters':>6s} "
        f"{'fit+traj s':>10s} {'err h %':>8s} {'err M %':>8s} {'speedup':>8s} "
        f"{'loop s':>7s} {'ideal s':>8s} {'/ideal':>7s} {'to 0.01 %':>9s} "
        f"{'idle doe/decide/wait worker-s':>30s}"
    )
    for r in out["runs"]:
        err = r["error_vs_reference"] or {}
        print(
            f"{r['mode']:10s} {r['workers']:7d} {r['wall_s']:8.1f} {r['exact_calls']:6d} "
            f"{r['iterations']:6d} {r['decision_s']:10.1f} "
            f"{err.get('alt_mean_pct', float('nan')):8.3f} "
            f"{err.get('mach_mean_pct', float('nan')):8.3f} {r['speedup']:7.1f}x "
            f"{r['loop_s']:7.1f} {r['ideal_s']:8.1f} {r['over_ideal']:6.2f}x "
            f"{_seconds(r['time_to_accuracy_s'].get('0.01')):>9s} "
            f"{_idle_line(r['idle_worker_s']):>30s}"
        )
    for n, gain in out["async_over_sync"].items():
        print(f"async vs sync with {n} workers: {gain:.2f}x faster")


# -- one run (child process) -----------------------------------------------------------


def _one_run(args: argparse.Namespace) -> dict[str, Any]:
    """One study on ``args.workers`` local workers; the summary as a JSON-able row."""
    from altraj.common.session import router_transport
    from altraj.orchestrator.commands.run import (
        free_port,
        start_workers,
        stop_workers,
        watch_workers,
    )
    from altraj.orchestrator.commands.study import progress_printer
    from altraj.orchestrator.dispatcher import DispatcherConfig
    from altraj.orchestrator.reference import load_reference
    from altraj.orchestrator.service import open_store, serve_study

    n = int(args.workers)
    config = _config(args.config, args.mode, args.budget, n)
    reference = load_reference(Path(args.tmp) / "reference.h5")
    study_name = f"speedup-{args.mode}-{n}"
    store = open_store(Path(args.tmp) / f"{study_name}.h5", config, study_name, resume=False)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = start_workers(n, endpoint, study_name, args.cost)
    marks: dict[str, float] = {"opened": time.perf_counter(), "decision_s": 0.0}
    history: list[tuple[float, float]] = []  # (time, headline error [%]) per iteration
    samplers: list[PoolSampler] = []  # set up once the workers are connected
    timers: list[WaitTimer] = []
    idle_slots: list[int] = []  # per iteration

    def progress(event: dict[str, Any]) -> None:
        if event.get("event") == "iteration":  # refit + surrogate trajectory, on the loop
            marks["decision_s"] += event["fit_s"] + event["trajectory_s"]
            marks.setdefault("first_decision", time.perf_counter())
            if timers:  # idle slots once the iteration's points are queued (none left)
                idle_slots.append(timers[0].idle_slots())
            if "alt_mean_pct" in event:
                error = max(event["alt_mean_pct"], event["mach_mean_pct"])
                history.append((time.perf_counter(), error))
        progress_printer(event)

    def ready(study: Any) -> None:
        watch_workers(procs, study)
        dispatcher = study.evaluator.dispatcher
        deadline = time.monotonic() + CONNECT_TIMEOUT_S
        while len(dispatcher.snapshot().workers) < n and time.monotonic() < deadline:
            time.sleep(0.02)
        timers.append(WaitTimer(study.evaluator))
        study.evaluator = timers[0]
        samplers.append(PoolSampler(dispatcher.running_count, timers[0].waiting.is_set))
        samplers[0].start()
        marks["ready"] = time.perf_counter()
        marks["load_start"] = os.getloadavg()[0]

    try:
        summary = serve_study(
            config,
            study_name,
            store,
            router_transport((endpoint,)),
            reference=reference,
            dispatcher_config=DispatcherConfig(max_attempts=config.failures.max_attempts),
            on_progress=progress,
            on_ready=ready,
        )
        end = time.perf_counter()
        wall = end - marks["ready"]
    finally:
        for sampler in samplers:
            sampler.stop()
        stop_workers(procs)
        selected = [len(it.selected_job_ids) for it in store.record.iterations]
        store.close()
    idle = idle_breakdown(
        samplers[0].samples, n, marks["ready"], end, marks.get("first_decision", end)
    )
    busy_worker_s = idle.pop("busy")
    return {
        "mode": args.mode,
        "workers": n,
        "wall_s": wall,
        "connect_wait_s": marks["ready"] - marks["opened"],
        "decision_s": marks["decision_s"],
        "loop_s": wall - timers[0].wait_s,  # the loop not waiting for a result
        "busy_worker_s": busy_worker_s,
        "idle_worker_s": idle,
        "idle_slots": idle_slots,
        "selected": selected,  # points per iteration
        "load_start": marks["load_start"],
        "load_end": os.getloadavg()[0],
        "exact_calls": summary.exact_calls,
        "failed_calls": summary.failed_calls,
        "iterations": summary.iterations,
        "stop_reason": summary.stop_reason,
        "error_vs_reference": summary.error_vs_reference,
        "calls_to_accuracy": summary.calls_to_accuracy,
        "time_to_accuracy_s": time_to_accuracy(history, marks["ready"]),
    }


def time_to_accuracy(history: list[tuple[float, float]], start: float) -> dict[str, float | None]:
    """Wall time [s] from ``start`` to the iteration from which the headline error
    (max of the altitude and Mach errors, %) stays below 0.1 and 0.01 %, None if never
    (the rule of :func:`altraj.orchestrator.core.metrics.calls_to_accuracy`, on time)."""
    out: dict[str, float | None] = {}
    for level in (0.1, 0.01):
        reached = None
        for t, error in reversed(history):
            if error >= level:
                break
            reached = t - start
        out[f"{level:g}"] = reached
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m altraj.bench.speedup --one --mode M --workers N --tmp DIR``: one JSON line."""
    import logging

    parser = argparse.ArgumentParser(prog="altraj.bench.speedup")
    add_arguments(parser)
    parser.add_argument("--one", action="store_true", required=True)
    parser.add_argument("--mode", choices=MODES, required=True)
    parser.add_argument("--tmp", required=True)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    os.environ.setdefault("ZENOH_LOG", "error")
    sys.stdout.write(json.dumps(_one_run(args)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
