"""``altraj bench engine``: the engine's operating point along a scenario's exact reference.

At each accepted step of the direct reference (``--scenario`` / ``--config``): altitude,
Mach, far, the combustor-entry static temperature T3 [K], Mach number M3 and pressure p3,
T3/T0 (the cycle static temperature ratio psi of Heiser & Pratt), the ignition efficiency,
the peak Tt/Tt* the burning fuel asks of the combustor (> 1: thermally choked, heat
capped), the choking far and the internal engine force ("thrust") [kN]; then the ranges
over the flight and whether every step is in the started regime (docs/model.md).
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from altraj.common.atmosphere import atmosphere
from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args

if TYPE_CHECKING:
    from altraj.orchestrator.config import StudyConfig

COLUMNS = (
    ("t_s", "t [s]", "{:7.1f}"),
    ("h_km", "h [km]", "{:7.2f}"),
    ("mach", "M", "{:6.2f}"),
    ("far", "far", "{:7.4f}"),
    ("t3_k", "T3 [K]", "{:7.0f}"),
    ("psi", "T3/T0", "{:6.2f}"),
    ("m3", "M3", "{:5.2f}"),
    ("p3_kpa", "p3 [kPa]", "{:8.1f}"),
    ("ignition", "eta_ign", "{:7.3f}"),
    ("tt_ratio", "Tt/Tt*", "{:7.3f}"),
    ("choking_far", "far_choke", "{:9.4f}"),
    ("thrust_kn", "thrust [kN]", "{:11.1f}"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--every", type=int, default=1, metavar="K", help="print every K-th step")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def engine_rows(config: StudyConfig) -> tuple[list[dict[str, float]], bool, dict[str, int]]:
    """One row per accepted step of the reference, whether all are started, and its cost."""
    from altraj.orchestrator.reference import compute_reference, exact_model

    ref = compute_reference(config)
    model = exact_model(config)
    rows, started = [], True
    for t, z in zip(ref.trajectory.t, ref.trajectory.z, strict=True):
        e = model.engine_state(z)
        started &= e.started(model.vehicle)
        rows.append(
            {
                "t_s": float(t),
                "h_km": float(z[0]) / 1e3,
                "mach": float(z[1]),
                "far": float(z[4]),
                "t3_k": e.entry_temperature_k,
                "psi": e.entry_temperature_k / atmosphere(float(z[0])).temperature_k,
                "m3": e.entry_mach,
                "p3_kpa": e.entry_pressure_pa / 1e3,
                "ignition": e.ignition_efficiency,
                "tt_ratio": e.wanted_tt_ratio,
                "choking_far": e.choking_far,
                "thrust_kn": e.thrust_n / 1e3,
            }
        )
    cost = {
        "exact_calls": ref.exact_calls,
        "rhs_evaluations": ref.rhs_evaluations,
        "steps": len(ref.trajectory.t) - 1,
    }
    return rows, started, cost


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    rows, started, cost = engine_rows(config)
    ranges = {key: [min(r[key] for r in rows), max(r[key] for r in rows)] for key, *_ in COLUMNS}
    if args.json:
        doc = {"scenario": config.scenario.name, "reference": cost, "started_everywhere": started}
        print(json.dumps({**doc, "ranges": ranges, "rows": rows}))
        return 0
    print(" ".join(f"{label:>{len(fmt.format(0.0))}}" for _, label, fmt in COLUMNS))
    every = max(1, args.every)
    for k, r in enumerate(rows):
        if k % every == 0 or k == len(rows) - 1:
            print(" ".join(fmt.format(r[key]) for key, _, fmt in COLUMNS))
    for key, label, _ in COLUMNS[4:]:
        lo, hi = ranges[key]
        print(f"{label:>12}: {lo:.4g} .. {hi:.4g}")
    print(
        f"scenario {config.scenario.name}: {cost['steps']} steps, {cost['rhs_evaluations']} RHS "
        f"evaluations, {cost['exact_calls']} exact calls; started (burning, not choked) "
        f"at every step: {'yes' if started else 'NO'}"
    )
    return 0
