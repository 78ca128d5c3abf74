"""``altraj worker --processes N``: N independent worker processes on one machine.

Each child is started with the ``spawn`` method (never fork: this parent opens no
Zenoh session, and a forked Zenoh runtime hangs), runs
:func:`altraj.worker.service.run_worker` with its own session and the id
``<id>-<i>``. A stop signal to the parent is forwarded to every child (the first
one lets them finish their current job, a second one abandons it); SIGINT is
ignored by the parent, since a terminal's Ctrl-C reaches the children directly.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import signal
from types import FrameType

from altraj.worker.service import WorkerOptions, default_worker_id, run_worker


def run_pool(options: WorkerOptions, processes: int) -> int:
    """Run ``processes`` workers until they all exit; returns the worst exit status."""
    context = multiprocessing.get_context("spawn")
    base = options.worker_id or default_worker_id()
    children = [
        context.Process(
            target=_child,
            args=(dataclasses.replace(options, worker_id=f"{base}-{i}"),),
            name=f"altraj-worker-{i}",
        )
        for i in range(processes)
    ]

    def forward(_signum: int, _frame: FrameType | None) -> None:
        for child in children:
            if child.pid is not None and child.exitcode is None:
                child.terminate()  # SIGTERM: the child's own handler decides

    previous = {
        signal.SIGTERM: signal.signal(signal.SIGTERM, forward),
        # a terminal's Ctrl-C already reaches every child of the foreground group
        signal.SIGINT: signal.signal(signal.SIGINT, signal.SIG_IGN),
    }
    try:
        for child in children:
            child.start()
        for child in children:
            child.join()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return max((abs(child.exitcode or 0) for child in children), default=0)


def _child(options: WorkerOptions) -> None:
    raise SystemExit(run_worker(options))
