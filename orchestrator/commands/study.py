"""``altraj study``: one in-process active-learning study on the representative model."""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from altraj.common.errors import UserError
from altraj.orchestrator.commands.common_args import (
    add_config_argument,
    config_from_args,
    print_json,
)
from altraj.orchestrator.commands.output import (
    ProgressPrinter,
    announced_reference,
    print_summary,
)
from altraj.worker.adapters.spec import add_adapter_arguments, spec_from_args

if TYPE_CHECKING:  # the loop imports scipy (~0.5 s), the config builds its pydantic
    # models (~0.1 s): neither for --help or a bad argument
    from altraj.orchestrator.config import StudyConfig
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
    add_adapter_arguments(parser)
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
    from altraj.orchestrator.config import parse_config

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
    from altraj.orchestrator.config import parse_config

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
    if not path.parent.is_dir():
        raise UserError(f"cannot create the store {path}: no such directory {path.parent}")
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


progress_printer = ProgressPrinter()  # the progress table on stderr (commands/output.py)


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator import provenance

    provenance.prefetch()  # git runs while the loop is imported (start-up, issue 15)
    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.reference import exact_model, load_reference
    from altraj.orchestrator.store import StudyStore
    from altraj.orchestrator.study import Study, new_record

    if args.resume:
        if not args.out:
            raise UserError("--resume needs --out FILE.h5, the study to continue")
        store = StudyStore.resume(args.out)
        config = resumed_config(args, store.record.config_json, args.out)
    else:
        config = apply_overrides(config_from_args(args), args)
        store = None
        if args.out:
            writable_store(args.out, args.force)  # before the reference is computed
    spec = spec_from_args(args)
    builtin = spec.name == "representative"
    reference = (  # a direct reference of the user's code costs thousands of its calls
        load_reference(args.reference)
        if args.reference
        else announced_reference(config, cache_dir(args.out), args.quiet)
        if builtin
        else None
    )
    # the built-in model of the scenario's own vehicle, or the user's adapter
    adapter = None if builtin and not spec.options else spec.build()
    function = exact_model(config).evaluate_point if adapter is None else adapter
    try:
        identity = spec.identity  # looks the adapter's version up: once, not per user
        if not args.resume and args.out:  # only now: a failed start leaves no empty store
            store = StudyStore.create(writable_store(args.out, args.force), new_record(config))
        study = Study(
            config,
            LocalEvaluator(function, max_attempts=config.failures.max_attempts, adapter=identity),
            store=store,
            reference=reference,
            on_progress=None if args.quiet else progress_printer,
            adapter=identity,
        )
        summary = study.run()
    finally:
        if adapter is not None:
            adapter.close()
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
