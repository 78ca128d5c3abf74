"""``altraj study``: one in-process active-learning study on the representative model."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from altraj.common.errors import UserError
from altraj.orchestrator.commands.common_args import (
    add_config_argument,
    config_from_args,
    print_json,
)
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.study import StudySummary


def add_study_overrides(parser: argparse.ArgumentParser) -> None:
    """--strategy, --mode, --seed, --budget: override the config's values."""
    parser.add_argument(
        "--strategy", help="infill strategy: gp (the paper's), random, none, or another registered"
    )
    parser.add_argument(
        "--mode",
        choices=["sync", "async"],
        help="sync: the paper's iterations; async: pool filling",
    )
    parser.add_argument("--seed", type=int, help="seed of the initial DoE (and random infill)")
    parser.add_argument("--budget", type=int, help="maximum exact calls, initial DoE included")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    add_study_overrides(parser)
    parser.add_argument("--out", metavar="FILE.h5", help="study store (HDF5 + journal)")
    parser.add_argument("--resume", action="store_true", help="continue the study in --out")
    add_force_argument(parser)
    parser.add_argument(
        "--reference", metavar="FILE.h5", help="reference trajectory (default: computed, cached)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def apply_overrides(config: StudyConfig, args: argparse.Namespace) -> StudyConfig:
    """The config with the command-line overrides of :func:`add_study_overrides`,
    validated like the file."""
    data = config.model_dump(mode="json")
    for option, (section, key) in {
        "strategy": ("infill", "strategy"),
        "mode": ("infill", "mode"),
        "seed": ("infill", "seed"),
        "budget": ("stop", "budget"),
    }.items():
        value = getattr(args, option, None)
        if value is not None:
            data[section][key] = value
    return parse_config(data, "command line")


def resumed_config(args: argparse.Namespace, config_json: str, source: str) -> StudyConfig:
    """A resumed study's stored config with the command-line overrides (e.g. a larger
    ``--budget`` to extend a study that stopped on its budget); ``--config`` and
    ``--scenario`` are refused."""
    if args.config or getattr(args, "scenario", None):
        raise UserError(
            "--config/--scenario cannot be combined with --resume: a study keeps its config"
        )
    stored = parse_config(json.loads(config_json), source)
    strategy = stored.infill.strategy
    if getattr(args, "strategy", None) not in (None, strategy):
        raise UserError(f"--strategy: the study in {source} is a {strategy!r} study")
    if stored.infill.offline and getattr(args, "budget", None) is not None:
        raise UserError("--budget: an offline ('none') study is one DoE; start a new one")
    return apply_overrides(stored, args)


def add_force_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--force", action="store_true", help="overwrite an existing --out (and its journal)"
    )


def writable_store(out: str, force: bool) -> Path:
    """``out`` as the path of a new store; an existing study is never overwritten
    unless ``force`` (its evaluations may have cost days of CFD)."""
    path = Path(out)
    if path.exists() and not force:
        raise UserError(f"{path} exists: pass --resume to continue it, or --force to overwrite it")
    return path


def fresh_default(stem: str) -> Path:
    """``<stem>.h5``, or ``<stem>-2.h5``, ``-3``... : the first that does not exist yet."""
    candidates = (Path(f"{stem}.h5" if k == 1 else f"{stem}-{k}.h5") for k in range(1, 10_000))
    return next(p for p in candidates if not p.exists())


def cache_dir(out: str | None) -> Path:
    """Where the reference is cached: next to the study, else the user's cache."""
    if out:
        return Path(out).resolve().parent
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "altraj"


def progress_printer(event: dict[str, Any]) -> None:
    """One line per iteration on stderr: iteration, calls, max std, trajectory change."""
    if event["event"] != "iteration":
        return
    change = event["change"]
    change_s = "-" if change is None or math.isinf(change) else f"{change:.2e}"
    std = " ".join(f"{s:.2e}" for s in event["max_std"])
    err = ""
    if "alt_mean_pct" in event:
        err = f"  err h {event['alt_mean_pct']:.2e}% M {event['mach_mean_pct']:.2e}%"
    filled = min(20, round(20 * event["calls"] / max(event["budget"], 1)))
    bar = "#" * filled + "." * (20 - filled)
    print(
        f"iter {event['iteration']:3d}  [{bar}] {event['calls']:4d}/{event['budget']} calls  "
        f"max std [{std}]  "
        f"change {change_s}  t_end {event['t_end_s']:.1f} s{err}",
        file=sys.stderr,
        flush=True,
    )


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.reference import cached_reference, exact_model, load_reference
    from altraj.orchestrator.store import StudyStore
    from altraj.orchestrator.study import Study, new_record

    if args.resume:
        if not args.out:
            raise UserError("--resume needs --out FILE.h5, the study to continue")
        store = StudyStore.resume(args.out)
        config = resumed_config(args, store.record.config_json, args.out)
    else:
        config = apply_overrides(config_from_args(args), args)
        store = (
            StudyStore.create(writable_store(args.out, args.force), new_record(config))
            if args.out
            else None
        )
    reference = (
        load_reference(args.reference)
        if args.reference
        else cached_reference(config, cache_dir(args.out))
    )
    study = Study(
        config,
        LocalEvaluator(
            exact_model(config).evaluate_point, max_attempts=config.failures.max_attempts
        ),
        store=store,
        reference=reference,
        on_progress=None if args.quiet else progress_printer,
    )
    summary = study.run()
    if store is not None:
        store.close()
    if args.json:
        print_json({**summary_dict(summary), "out": args.out})
    else:
        print_summary(summary, args.out)
    return 0


def summary_dict(summary: StudySummary) -> dict[str, Any]:
    """The JSON summary of a study (``--json``): the run, the error against the
    reference after the last iteration, its history per iteration (``error_history``),
    the headline ``calls_to_accuracy`` (exact calls to get and stay below 0.1, 0.01,
    0.001 % of the larger of the altitude and Mach mean errors; null where not reached)
    and the metric's floor (``metric_floor``); docs/benchmarks.md, "Accuracy"."""
    return asdict(summary)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.2g} %"


def print_summary(summary: StudySummary, out: str | None) -> None:
    """A short human summary on stdout."""
    err = summary.error_vs_reference or {}
    floor = summary.metric_floor or {}
    where = f"; store {out}" if out else ""
    reached = summary.calls_to_accuracy or {}
    below = ", ".join(
        f"{level} %: {'not reached' if calls is None else f'{calls} calls'}"
        + (" (below the floor)" if floor and float(level) < floor["error_pct"] else "")
        for level, calls in reached.items()
    )
    print(
        f"study ({summary.strategy}, seed {summary.seed}): {summary.exact_calls} exact calls "
        f"({summary.failed_calls} failed), {summary.iterations} iterations, "
        f"{summary.wall_s:.1f} s{where}\n  stopped by {summary.stop_reason}: "
        f"{summary.stop_message}\n  error vs reference: altitude "
        f"{err.get('alt_mean_pct', float('nan')):.2g} %, Mach "
        f"{err.get('mach_mean_pct', float('nan')):.2g} % (metric floor "
        f"{_pct(floor.get('error_pct'))})" + (f"\n  calls to accuracy: {below}" if below else "")
    )
