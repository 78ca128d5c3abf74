"""``altraj orchestrator``: serve one study to a pool of Zenoh workers."""

from __future__ import annotations

import argparse
import socket
import sys
from pathlib import Path

from altraj.common.errors import UserError
from altraj.common.logs import add_logging_arguments, configure_logging
from altraj.common.session import (
    TransportConfig,
    add_transport_arguments,
    transport_from_args,
    warn_if_exposed,
)
from altraj.orchestrator.commands.common_args import (
    add_config_argument,
    config_from_args,
    print_json,
)
from altraj.orchestrator.commands.study import (
    add_study_overrides,
    apply_overrides,
    print_summary,
    progress_printer,
    resumed_config,
    summary_dict,
)
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.store import StudyStore, TrajectoryArrays
from altraj.worker.adapters.spec import add_adapter_arguments, spec_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--study", required=True, help="study name (key prefix altraj/<study>/)")
    parser.add_argument("--out", metavar="FILE.h5", help="study store (default: STUDY.h5)")
    parser.add_argument("--resume", action="store_true", help="continue the study in --out")
    add_study_overrides(parser)
    add_adapter_arguments(parser, default=None)
    parser.add_argument(
        "--reference",
        metavar="FILE.h5|auto",
        help="reference trajectory to report errors against; 'auto' computes it with the "
        "representative model (only meaningful if the workers run that model)",
    )
    parser.add_argument(
        "--lease",
        type=float,
        default=600.0,
        metavar="SECONDS",
        help="job deadline after it is handed out (default 600)",
    )
    parser.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        metavar="N",
        help="leases per job before it is reported failed (default 3)",
    )
    parser.add_argument(
        "--reconnect-grace",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="how long a worker whose link dropped keeps its job, and how long a resumed "
        "job waits for the live worker of its last lease (default 10)",
    )
    parser.add_argument(
        "--queue",
        type=int,
        default=0,
        metavar="N",
        help="jobs allowed to wait beyond the idle workers (default 0)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    add_logging_arguments(parser)
    add_transport_arguments(parser, listen=True)


def resolve_reference(
    option: str | None, config: StudyConfig, out: Path, quiet: bool = False
) -> TrajectoryArrays | None:
    """The reference trajectory named by ``--reference`` (None, 'auto' or a file)."""
    from altraj.orchestrator.commands.output import announced_reference
    from altraj.orchestrator.reference import load_reference

    if option is None:
        return None
    if option == "auto":
        return announced_reference(config, out.resolve().parent, quiet)
    return load_reference(option)


def discard_store(out: Path) -> None:
    """Delete a store this run created and recorded nothing in (and its journal)."""
    from altraj.orchestrator.store import journal_path

    for path in (out, journal_path(out)):
        path.unlink(missing_ok=True)


def untrimmable(store: StudyStore) -> None:
    """A study that ran out of infill because its surrogate trajectory cannot be trimmed
    failed, it did not converge: say so in one line (exit 2), like ``altraj study``."""
    record = store.record
    last = record.iterations[-1].trajectory.attrs if record.iterations else {}
    if record.stop_reason == "exhausted" and last.get("status") == "no_trim":
        raise UserError(
            f"the trajectory cannot be trimmed in this domain after {len(record.doe)} exact "
            f"calls: {last.get('message', '')} (the store {store.path} keeps them)"
        )


def _announce(args: argparse.Namespace, transport: TransportConfig, out: Path, done: int) -> None:
    """The first line on stderr, once the router listens: where, which study, which store."""
    if args.quiet:
        return
    resumed = f" (resumed: {done} exact calls done)" if args.resume else ""
    host = socket.gethostname()
    endpoint = transport.listen[0].replace("0.0.0.0", host).replace("[::]", host)
    print(
        f"altraj orchestrator: study {args.study!r} listening on {', '.join(transport.listen)}, "
        f"store {out}{resumed}\n"
        f"  workers: altraj worker --connect {endpoint} --study {args.study}",
        file=sys.stderr,
        flush=True,
    )


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator.dispatcher import DispatcherConfig
    from altraj.orchestrator.service import open_store, serve_study

    configure_logging(args)
    declared = spec_from_args(args).identity if args.adapter else ""  # before any store
    out = Path(args.out or f"{args.study}.h5")
    if args.resume and not out.exists():
        raise UserError(f"--resume: no study store at {out}")
    if not args.resume and out.exists():
        raise UserError(f"{out} exists: pass --resume to continue it, or another --out")
    bad_attempts = args.max_attempts is not None and args.max_attempts < 1
    if args.lease <= 0 or bad_attempts or args.queue < 0 or not args.reconnect_grace >= 0:
        raise UserError(
            "--lease must be > 0, --max-attempts >= 1, --queue >= 0 and --reconnect-grace >= 0"
        )
    if args.resume:
        from altraj.orchestrator.store import load_study

        stored = load_study(out)
        if stored.study != args.study:
            raise UserError(
                f"--resume: {out} holds study {stored.study!r}, not {args.study!r} "
                f"(pass --study {stored.study} to continue it, or another --out)"
            )
        config = resumed_config(args, stored.config_json, str(out))
    else:
        config = apply_overrides(config_from_args(args), args)
    transport = transport_from_args(args, mode="router")
    warn_if_exposed(transport)
    store = open_store(out, config, args.study, args.resume)
    try:
        summary = serve_study(
            config,
            args.study,
            store,
            transport,
            dispatcher_config=DispatcherConfig(
                lease_s=args.lease,
                max_attempts=args.max_attempts or config.failures.max_attempts,  # None: config
                reconnect_grace_s=args.reconnect_grace,
            ),
            queue_allowance=args.queue,
            reference=resolve_reference(args.reference, config, out, args.quiet),
            on_progress=None if args.quiet else progress_printer,
            adapter=declared,
            on_ready=lambda study: _announce(args, transport, out, len(store.record.doe)),
        )
    except BaseException:
        store.close()
        if not args.resume and not store.record.doe:
            discard_store(out)  # a failed start: the corrected command must not be refused
        raise
    store.close()
    untrimmable(store)
    if args.json:
        print_json({**summary_dict(summary), "out": str(out)})
    else:
        print_summary(summary, str(out))
    return 0
