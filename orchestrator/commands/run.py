"""``altraj run``: the whole distributed study on this machine.

An embedded Zenoh router on 127.0.0.1 (a free port), the orchestrator in this
process and N worker processes of the representative model, run to the study's
stop; then the summary, the error against the reference, the store and a plot.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from altraj.common.errors import UserError
from altraj.common.logs import add_logging_arguments, configure_logging
from altraj.common.processes import altraj_command, spawn, stop_processes
from altraj.orchestrator.commands.common_args import (
    add_config_argument,
    config_from_args,
    print_json,
)
from altraj.orchestrator.commands.output import announced_reference
from altraj.orchestrator.commands.study import (
    add_force_argument,
    add_study_overrides,
    apply_overrides,
    cache_dir,
    fresh_default,
    print_summary,
    progress_printer,
    summary_dict,
    writable_store,
)
from altraj.worker.adapters.spec import add_adapter_arguments, spec_from_args

if TYPE_CHECKING:  # the loop imports scipy (~0.5 s): not for --help or a bad argument
    from altraj.orchestrator.study import Study

WORKER_STOP_S = 30.0  # how long workers get to finish their job after SIGTERM


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    add_study_overrides(parser)
    add_adapter_arguments(parser)
    parser.add_argument("--workers", type=int, default=2, metavar="N", help="worker processes")
    parser.add_argument(
        "--cost",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="artificial cost of one exact call (default 0)",
    )
    parser.add_argument(
        "--out",
        metavar="FILE.h5",
        help="study store (default altraj-run.h5, or altraj-run-N.h5 if that exists)",
    )
    parser.add_argument("--study", default="local", help="study name (default local)")
    parser.add_argument(
        "--listen",
        metavar="ENDPOINT",
        help="Zenoh endpoint of the embedded router, e.g. tcp/127.0.0.1:7447, so that a "
        "monitor can be started before the study (default: a free port on 127.0.0.1)",
    )
    parser.add_argument(
        "--plot",
        metavar="FILE.png",
        help="trajectory plot (default FILE.png next to --out, if matplotlib)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    add_logging_arguments(parser)
    add_force_argument(parser)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listen_endpoint(option: str | None) -> tuple[str, str]:
    """(endpoint the router listens on, endpoint the local workers connect to) for
    ``--listen`` (None: a free port on 127.0.0.1). A port in use is refused here, in one
    line, rather than by the router."""
    if option is None:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        return endpoint, endpoint
    protocol, _, address = option.partition("/")
    host, _, port = address.rpartition(":")
    if protocol != "tcp" or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UserError(f"--listen {option!r}: need tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    host = host.strip("[]")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        try:
            s.bind((host, int(port)))
        except OSError as exc:
            raise UserError(f"--listen {option}: cannot listen there: {exc.strerror}") from None
    local = "127.0.0.1" if host in ("0.0.0.0", "") else ("::1" if host == "::" else host)
    return option, f"tcp/{'[' + local + ']' if ':' in local else local}:{port}"


def start_workers(
    n: int, endpoint: str, study: str, cost: float, adapter_args: Sequence[str] = ()
) -> list[subprocess.Popen]:
    """N worker processes (started before this process opens any Zenoh session): the
    representative model (``cost``: its artificial cost per call [s]), or the adapter of
    ``adapter_args`` (``--adapter NAME [--adapter-config FILE]``)."""
    cmd = altraj_command(
        "worker", "--connect", endpoint, "--study", study, "--quiet", *adapter_args
    )
    if not adapter_args:
        cmd += ["--cost", repr(cost)]
    return spawn([[*cmd, "--id", f"{study}-w{i}"] for i in range(n)])


def watch_workers(workers: list[subprocess.Popen], study: Study) -> None:
    """Abort the study if every worker process has exited (nothing would evaluate)."""

    def watch() -> None:
        while not all(w.poll() is not None for w in workers):
            time.sleep(0.5)
        codes = sorted({w.returncode for w in workers})
        study.abort(f"every worker process exited (exit codes {codes}); see their errors above")

    threading.Thread(target=watch, name="altraj-run-watchdog", daemon=True).start()


def stop_workers(workers: list[subprocess.Popen]) -> None:
    stop_processes(workers, WORKER_STOP_S)


def run(args: argparse.Namespace) -> int:
    from altraj.common.session import router_transport
    from altraj.orchestrator.dispatcher import DispatcherConfig
    from altraj.orchestrator.service import open_store, serve_study

    if args.workers < 1:
        raise UserError(f"--workers must be at least 1, got {args.workers}")
    if not args.cost >= 0:
        raise UserError(f"--cost must be >= 0 seconds, got {args.cost}")
    configure_logging(args)
    config = apply_overrides(config_from_args(args), args)
    builtin = args.adapter == "representative"
    spec = spec_from_args(args, **({"cost_s": args.cost} if builtin else {}))
    spec.build().close()  # a bad adapter option is one line here, not N worker tracebacks
    listen, endpoint = listen_endpoint(args.listen)
    out = fresh_default("altraj-run") if args.out is None else writable_store(args.out, args.force)
    reference = announced_reference(config, cache_dir(str(out)), args.quiet) if builtin else None
    store = open_store(out, config, args.study, resume=False)
    if not args.quiet:
        print(
            f"altraj run: {args.workers} workers on {listen}, study {args.study!r}, store {out}\n"
            f"  watch it: altraj monitor --connect {endpoint} --study {args.study}",
            file=sys.stderr,
        )
    os.environ.setdefault("ZENOH_LOG", "error")
    adapter_args = [] if builtin else ["--adapter", spec.name]
    if args.adapter_config is not None and not builtin:
        adapter_args += ["--adapter-config", str(args.adapter_config.resolve())]
    workers = start_workers(args.workers, endpoint, args.study, args.cost, adapter_args)
    try:
        summary = serve_study(
            config,
            args.study,
            store,
            router_transport((listen,)),
            reference=reference,
            dispatcher_config=DispatcherConfig(max_attempts=config.failures.max_attempts),
            on_progress=None if args.quiet else progress_printer,
            on_ready=lambda study: watch_workers(workers, study),
            adapter=spec.identity,
        )
    finally:
        stop_workers(workers)
        store.close()
    plot = args.plot or str(out.with_suffix(".png"))
    try:
        from altraj.orchestrator.plots import plot_study

        record = store.record
        plot_study(
            reference,
            record.iterations[-1].trajectory,
            plot,
            f"altraj run: {summary.exact_calls} exact calls, {summary.iterations} iterations",
        )
    except UserError:
        plot = None  # matplotlib is optional
    if args.json:
        print_json({**summary_dict(summary), "out": str(out), "plot": plot})
    else:
        print_summary(summary, str(out))
        if plot:
            print(f"  plot: {plot}")
    return 0
