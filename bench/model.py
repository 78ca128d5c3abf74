"""``altraj bench model``: what one exact call, one trimmed RHS evaluation, one
atmosphere call and one GP row cost, and what the direct reference costs.

Every per-call figure is the median over ``--repeats`` sweeps of the mean time per
call along the reference trajectory (its accepted steps): the exact model
(``altraj.worker.models.representative.evaluate_point``) at the reference's z, the trimmed
right-hand side (``TrimmedDynamics.rhs`` with the exact model, the trim warm-started
from the previous step as in the integration) at its states, the scalar US 1976
atmosphere at its altitudes, and the GP bank fitted on the n = 250 realistic DoE
of :mod:`altraj.bench.decision` (all four means of one row, the Cm-only trim path, and the
trimmed RHS on the surrogate).
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from altraj.bench.timing import (
    format_table,
    machine,
    machine_line,
    median_us_per_item,
    progress,
)
from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args
from altraj.orchestrator.config import StudyConfig

if TYPE_CHECKING:
    from altraj.orchestrator.core.aero import AeroProvider
    from altraj.orchestrator.store import TrajectoryArrays

GP_SIZE = 250


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--repeats", type=int, default=7, help="sweeps per figure (median)")
    parser.add_argument(
        "--gp-size", type=int, default=GP_SIZE, help="DoE size of the timed GP bank"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


@dataclass(frozen=True)
class Timing:
    """One per-call figure: ``us`` [µs per call] over ``calls_per_sweep`` calls."""

    name: str
    us: float
    calls_per_sweep: int
    note: str = ""


@dataclass(frozen=True)
class ReferenceCost:
    """The direct reference at the config: counts and median wall time [s]."""

    rhs_evaluations: int
    exact_calls: int
    steps: int
    status: str
    wall_s: float
    exact_calls_per_rhs: float


def reference_cost(config: StudyConfig, repeats: int) -> tuple[ReferenceCost, TrajectoryArrays]:
    """Integrate the reference ``repeats`` times; its counts, median wall and trajectory."""
    from altraj.orchestrator.reference import compute_reference

    runs = [compute_reference(config) for _ in range(max(repeats, 1))]
    run = runs[0]
    cost = ReferenceCost(
        rhs_evaluations=run.rhs_evaluations,
        exact_calls=run.exact_calls,
        steps=len(run.trajectory.t),
        status=run.status,
        wall_s=statistics.median(r.wall_s for r in runs),
        exact_calls_per_rhs=run.exact_calls / run.rhs_evaluations,
    )
    return cost, run.trajectory


def rhs_timing(
    name: str,
    config: StudyConfig,
    provider: AeroProvider,
    reference: TrajectoryArrays,
    repeats: int,
) -> Timing:
    """µs per trimmed RHS evaluation on ``provider`` along the reference's states, with
    the provider calls (rows, trim iterations included) each evaluation makes."""
    from altraj.orchestrator.core.aero import CountingProvider
    from altraj.orchestrator.core.dynamics import TrimmedDynamics

    counting = CountingProvider(provider)
    dynamics = TrimmedDynamics(config, counting)
    items = list(zip(reference.t.tolist(), reference.states, strict=True))
    us = median_us_per_item(lambda tx: dynamics.rhs(*tx), items, repeats)
    per_rhs = counting.calls / dynamics.rhs_evaluations
    return Timing(name, us, len(items), f"{per_rhs:.2f} provider calls/RHS")


def gp_timings(
    config: StudyConfig, reference: TrajectoryArrays, repeats: int, size: int = GP_SIZE
) -> list[Timing]:
    """Single-row GP paths at n = ``size``: four means, Cm only, and the surrogate RHS."""
    from altraj.bench.decision import realistic_doe
    from altraj.orchestrator.core.gp import GPBank

    progress(f"fitting the GP bank on a realistic DoE of {size} points")
    doe = realistic_doe(config, size)
    bank = GPBank(config.domain.to_domain(), config.surrogate)
    bank.fit(doe.z, doe.y)
    rows = list(reference.z)
    n = len(rows)
    named: list[tuple[str, Callable[[np.ndarray], object]]] = [
        (f"GP bank evaluate, 1 row, n={size}", bank.evaluate),
        (f"GP Cm only (trim path), 1 row, n={size}", bank.pitching_moment),
    ]
    out = [Timing(name, median_us_per_item(fn, rows, repeats), n) for name, fn in named]
    out.append(rhs_timing(f"trimmed RHS, GP bank n={size}", config, bank, reference, repeats))
    return out


def measure(
    config: StudyConfig, repeats: int, gp_size: int = GP_SIZE
) -> tuple[ReferenceCost, list[Timing]]:
    """Every figure of this benchmark."""
    from altraj.common.atmosphere import atmosphere
    from altraj.orchestrator.reference import exact_model

    progress("integrating the reference")
    cost, reference = reference_cost(config, repeats)
    progress("timing the exact model, the RHS and the atmosphere")
    model = exact_model(config)
    points = list(reference.z)
    altitudes = reference.z[:, 0].tolist()
    timings = [
        Timing(
            "exact call (evaluate_point)",
            median_us_per_item(model.evaluate_point, points, repeats),
            len(points),
        ),
        rhs_timing("trimmed RHS, exact model", config, model, reference, repeats),
        Timing(
            "atmosphere, scalar", median_us_per_item(atmosphere, altitudes, repeats), len(altitudes)
        ),
    ]
    return cost, timings + gp_timings(config, reference, repeats, gp_size)


def tables(cost: ReferenceCost, timings: list[Timing]) -> str:
    """The per-call table and the reference's cost (Markdown)."""
    per_call = format_table(
        ["what", "µs per call", "calls per sweep", "note"],
        [[t.name, f"{t.us:.1f}", t.calls_per_sweep, t.note] for t in timings],
    )
    ref = format_table(
        ["reference (direct, exact model)", "value"],
        [
            ["RHS evaluations", cost.rhs_evaluations],
            ["exact calls (trim included)", cost.exact_calls],
            ["exact calls per RHS", f"{cost.exact_calls_per_rhs:.2f}"],
            ["accepted steps", cost.steps],
            ["status", cost.status],
            ["wall time [ms] (median)", f"{cost.wall_s * 1e3:.1f}"],
        ],
    )
    return per_call + "\n\n" + ref


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    cost, timings = measure(config, args.repeats, args.gp_size)
    info = machine()
    if args.json:
        doc = {
            "machine": info,
            "repeats": args.repeats,
            "reference": asdict(cost),
            "timings_us": [asdict(t) for t in timings],
        }
        print(json.dumps(doc, allow_nan=False))
        return 0
    print(machine_line(info))
    print(f"median of {args.repeats} sweeps along the reference trajectory\n")
    print(tables(cost, timings))
    return 0
