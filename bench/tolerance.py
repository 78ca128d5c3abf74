"""``altraj bench tolerance [--config F | --scenario N]``: how the direct RK45 run
converges with its tolerances, and the accuracy metric's floor.

Every run is the scenario's direct integration with the exact model at an rtol of
``--rtols`` (and the production one), every atol scaled by the same factor; its
error is the accuracy metric (docs/benchmarks.md, "Accuracy": mean relative errors
of altitude and Mach on the ``[accuracy]`` grid, from the dense outputs, and their
maximum, the headline) against the **reference**, the run at
``integrator.reference_tolerance_factor`` (0.01). The sweep shows:

* the direct baseline: exact calls against error, from rtol 1e-2 down to the
  production tolerance (factor 1) and below; the cheapest run below each
  accuracy level is the fair "x times fewer calls" baseline (``altraj bench
  robustness`` uses the same sweep);
* the metric's floor: the production run's error (factor 1), reported next to every
  error of a study;
* the reference's own convergence: a run ``--check-factor`` (0.1) times tighter
  than the reference, measured against it. Its error is how far the reference
  itself may be from the truth; it must lie well below the floor.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from altraj.bench.timing import format_table, machine, machine_line, progress
from altraj.common.errors import UserError
from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args
from altraj.orchestrator.reference import (
    cheapest_direct,
    compute_reference,
    direct_sweep,
    metric_of,
)

DEFAULT_RTOLS = "1e-2,3e-3,1e-3,3e-4,1e-4,3e-5,1e-5,3e-6,1e-6,3e-7,1e-7"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument(
        "--rtols",
        default=DEFAULT_RTOLS,
        help="comma-separated rtol values to run (atol scaled alike; the production "
        "rtol is always added)",
    )
    parser.add_argument(
        "--check-factor",
        type=float,
        default=0.1,
        help="the reference's convergence check runs this much tighter than it",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def sweep_factors(text: str, production_rtol: float) -> list[float]:
    """'1e-2,1e-3' -> the factors on the production tolerances of those rtols and of the
    production rtol itself (factor 1), loosest first; UserError on a bad entry."""
    try:
        rtols = {float(v) for v in text.split(",") if v.strip()}
    except ValueError:
        raise UserError(f"--rtols: not a list of numbers: {text!r}") from None
    if not rtols or not all(0 < r < 1 for r in rtols):
        raise UserError(f"--rtols: need numbers in (0, 1), got {text!r}")
    return sorted({r / production_rtol for r in rtols} | {1.0}, reverse=True)


def tolerance_study(config: Any, factors: list[float], check_factor: float) -> dict[str, Any]:
    """The sweep, the floor and the reference's own convergence (module docstring)."""
    progress("reference (tight tolerances) and the production run ...")
    reference = compute_reference(config)
    metric = metric_of(reference.trajectory, config)
    ref_factor = config.integrator.reference_tolerance_factor
    factors = [f for f in factors if f > ref_factor]  # tighter runs would measure the reference
    progress(f"direct sweep over {len(factors)} tolerances ...")
    rows = direct_sweep(config, factors, metric)
    check = direct_sweep(config, [ref_factor * check_factor], metric)[0]
    attrs = reference.trajectory.attrs
    return {
        "production_rtol": config.integrator.rtol,
        "reference": {
            "factor": ref_factor,
            "rtol": attrs["rtol"],
            "exact_calls": reference.exact_calls,
            "rhs_evaluations": reference.rhs_evaluations,
            "steps": len(reference.trajectory.t) - 1,
            "own_error": check,
        },
        "grid_step_s": metric.grid_step_s,
        "metric_floor": reference.floor,
        "production_exact_calls": reference.production_exact_calls,
        "rows": rows,
        "cheapest_direct": cheapest_direct(rows),
        "machine": machine(),
    }


def sweep_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table of a direct sweep: tolerance, cost, errors [%]."""
    return format_table(
        [
            "x production tol",
            "rtol",
            "steps",
            "RHS",
            "exact calls",
            "alt [%]",
            "Mach [%]",
            "max [%]",
        ],
        [
            [
                f"{r['factor']:g}",
                f"{r['rtol']:.3g}",
                str(r["steps"]),
                str(r["rhs_evaluations"]),
                str(r["exact_calls"]),
                f"{r['alt_mean_pct']:.2e}",
                f"{r['mach_mean_pct']:.2e}",
                f"{r['error_pct']:.2e}",
            ]
            for r in rows
        ],
    )


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    factors = sweep_factors(args.rtols, config.integrator.rtol)
    doc = tolerance_study(config, factors, args.check_factor)
    if args.json:
        print(json.dumps(doc, allow_nan=False))
        return 0
    ref, floor = doc["reference"], doc["metric_floor"]
    print(machine_line(doc["machine"]))
    print(sweep_table(doc["rows"]) + "\n")
    print(
        f"reference: rtol {ref['rtol']:.3g} (production x {ref['factor']:g}), "
        f"{ref['exact_calls']} exact calls, {ref['rhs_evaluations']} RHS evaluations, "
        f"{ref['steps']} steps; its own error (against a run x{args.check_factor:g} tighter) "
        f"{ref['own_error']['error_pct']:.2e} %"
    )
    print(
        f"metric floor (production rtol {doc['production_rtol']:g}, "
        f"{doc['production_exact_calls']} exact calls, vs the reference, grid "
        f"{doc['grid_step_s']:g} s): altitude {floor['alt_mean_pct']:.2e} %, Mach "
        f"{floor['mach_mean_pct']:.2e} %, max {floor['error_pct']:.2e} %"
    )
    cheapest = ", ".join(
        f"{level} %: {'-' if calls is None else calls}"
        for level, calls in doc["cheapest_direct"].items()
    )
    print(f"cheapest direct run below each level (exact calls): {cheapest}")
    return 0
