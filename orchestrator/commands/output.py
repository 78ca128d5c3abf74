"""What the study commands print: the progress table on stderr, the summary on stdout.

Progress: one header, then one row per iteration, each within :data:`WIDTH` columns::

      it  calls vs budget          std CD  std CL  std Cm  std mdot    change  stop  err h %    M %
       5  [#|..........]   30/250  2.7e-04 1.9e-04 2.8e-05      0.51   7.8e-03   0/5    0.012  0.038

``std X`` is the largest GP standard deviation of output X along the surrogate
trajectory (mdot in kg/s); ``err`` the mean relative error against the direct
reference, when it is known. The bar fills with the exact calls against the
budget; ``|`` marks where the stop rule's trend predicts the stop
(:mod:`altraj.orchestrator.core.forecast`);
``stop`` is how many of the ``patience`` iterations in a row the change has been
below tolerance. Numbers have two significant digits.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from altraj.orchestrator.config import StudyConfig
    from altraj.orchestrator.store import TrajectoryArrays
    from altraj.orchestrator.study import StudySummary  # the loop imports scipy (~0.5 s)

WIDTH = 100  # columns of every progress line
BAR = 12  # characters of the progress bar
STARTED = time.perf_counter()  # this module is imported as the command starts
STD_LABELS = ("CD", "CL", "Cm", "mdot")  # mdot in kg/s
STD_WIDTHS = (8, 8, 8, 10)


def sig(value: float | None, digits: int = 2) -> str:
    """``value`` with ``digits`` significant digits, compact exponent ("-" if unknown)."""
    if value is None or not math.isfinite(value):
        return "-"
    if value != 0 and not 1e-3 <= abs(value) < 1e4:
        mantissa, exp = f"{value:.{digits - 1}e}".split("e")
        return f"{mantissa}e{int(exp):+03d}"
    return f"{value:#.{digits}g}".rstrip(".")


def bar(calls: int, budget: int, predicted: int | None, width: int = BAR) -> str:
    """``[###|.....]``: calls against the budget, ``|`` at the predicted stop."""
    filled = min(width, round(width * calls / max(budget, 1)))
    cells = ["#"] * filled + ["."] * (width - filled)
    if predicted is not None and predicted < budget:
        cells[min(width - 1, round(width * predicted / max(budget, 1)))] = "|"
    return "[" + "".join(cells) + "]"


def progress_header(errors: bool = True) -> str:
    """The column labels of :func:`progress_row` (the same widths); ``errors``: with
    the columns of the error against the reference."""
    std = "".join(f"{'std ' + label:>{w}}" for label, w in zip(STD_LABELS, STD_WIDTHS, strict=True))
    calls, err = "calls vs budget", f"{'err h %':>7} {'M %':>7}"
    line = f"{'it':>4}  {calls:<{BAR + 11}}  {std}{'change':>10} {'stop':>5}  {err}"
    return line if errors else line[: -len(err)].rstrip()


def progress_row(event: dict[str, Any]) -> str:
    """One iteration event as a row under :func:`progress_header`."""
    std = "".join(f"{sig(s):>{w}}" for s, w in zip(event["max_std"], STD_WIDTHS, strict=False))
    stop = "-"
    if "patience" in event and event.get("stop_rule") != "budget":
        stop = f"{event.get('below', 0)}/{event['patience']}"
    err = "".join(
        f" {sig(event[k]):>{w}}"
        for k, w in (("alt_mean_pct", 7), ("mach_mean_pct", 7))
        if k in event
    )
    progress = bar(event["calls"], event["budget"], event.get("predicted_stop"))
    calls = f"{event['calls']:>4}/{event['budget']}"
    row = (
        f"{event['iteration']:>4}  {progress} {calls:<8}  {std}"
        f"{sig(event['change']):>10} {stop:>5} {err}"
    )
    if event.get("trajectory_status") not in (None, "final_time"):
        row += f"  {event['trajectory_status']} at {event['t_end_s']:.0f} s"
    return row.rstrip()[:WIDTH]


class ProgressPrinter:
    """The progress table on stderr: a header before a study's first row."""

    def __init__(self) -> None:
        self._last_iteration: int | None = None

    def __call__(self, event: dict[str, Any]) -> None:
        if event["event"] != "iteration":
            return
        if self._last_iteration is None or event["iteration"] <= self._last_iteration:
            print(progress_header("alt_mean_pct" in event), file=sys.stderr, flush=True)
        self._last_iteration = event["iteration"]
        print(progress_row(event), file=sys.stderr, flush=True)


def command_wall_s() -> float:
    """Wall time [s] since this process started (Linux: from /proc, so Python's start-up
    counts), else since this module was imported."""
    try:
        with open("/proc/self/stat", encoding="ascii") as f:
            start_ticks = int(f.read().rpartition(")")[2].split()[19])
        with open("/proc/uptime", encoding="ascii") as f:
            uptime = float(f.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - STARTED


def stop_sentence(reason: str, message: str) -> str:
    """Why a study stopped, as one sentence."""
    if not reason:
        return "Not stopped: the study is running, or its process was killed (--resume)."
    if reason == "stopped":
        return (
            "Stopped on request (a signal, a time limit or the control key); --resume continues it."
        )
    text = message or f"stopped ({reason})"
    return text[0].upper() + text[1:].rstrip(".") + "."


def print_summary(summary: StudySummary, out: str | None) -> None:
    """A short human summary on stdout; the wall time is the whole command's."""
    err = summary.error_vs_reference or {}
    where = f"\n  store: {out}" if out else ""
    wall = command_wall_s()
    floor = summary.metric_floor or {}
    errors = (
        f"\n  error vs reference: altitude {sig(err.get('alt_mean_pct'), 3)} %, "
        f"Mach {sig(err.get('mach_mean_pct'), 3)} % (metric floor "
        f"{sig(floor.get('error_pct'), 2)} %)"
        if err
        else "\n  error vs reference: - (no reference)"
    )
    reached = summary.calls_to_accuracy or {}
    below = ", ".join(
        f"{level} %: {'not reached' if calls is None else f'{calls} calls'}"
        + (" (below the floor)" if floor and float(level) < floor["error_pct"] else "")
        for level, calls in reached.items()
    )
    accuracy = f"\n  calls to accuracy: {below}" if below else ""
    stop = stop_sentence(summary.stop_reason, summary.stop_message)
    print(
        f"study ({summary.strategy}, seed {summary.seed}): {summary.exact_calls} exact calls "
        f"({summary.failed_calls} failed), {summary.iterations} iterations, {wall:.1f} s "
        f"(study loop {summary.wall_s:.1f} s)\n  {stop}{errors}{accuracy}{where}"
    )


def announced_reference(config: StudyConfig, directory: Path, quiet: bool) -> TrajectoryArrays:
    """The cached reference trajectory of ``config`` in ``directory`` (computed once),
    with one line on stderr saying where it is and whether it was computed now."""
    from altraj.orchestrator.reference import cache_path, cached_reference

    path = cache_path(config, directory)
    existed = path.exists()
    reference = cached_reference(config, directory)
    if not quiet:
        how = "cached" if existed else f"computed, {reference.attrs.get('exact_calls')} exact calls"
        print(f"reference: {path} ({how})", file=sys.stderr, flush=True)
    return reference
