"""``altraj bench tolerance``: how the direct reference converges with the RK45 tolerances.

For rtol (and atol, scaled alike) halved step by step from ``--rtol-max``, the
reference's RHS evaluations, exact calls and final altitude and Mach, and the
change of those by the halving. The issue's rule: the reference is the loosest
setting for which halving the tolerances moves the final altitude and Mach by
less than 0.01 %.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.reference import compute_reference

CHANGE_LIMIT_PCT = 0.01


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--rtol-max", type=float, default=1.28e-2, help="loosest rtol tried")
    parser.add_argument("--halvings", type=int, default=10, help="how many times to halve it")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def scaled(config: StudyConfig, rtol: float) -> StudyConfig:
    """The config with rtol and every atol scaled by the same factor."""
    factor = rtol / config.integrator.rtol
    data = config.model_dump(mode="json")
    data["integrator"]["rtol"] = rtol
    data["integrator"]["atol"] = [a * factor for a in config.integrator.atol]
    return parse_config(data, "bench tolerance")


def run(args: argparse.Namespace) -> int:
    base = config_from_args(args)
    rows, previous = [], None
    for k in range(args.halvings + 1):
        rtol = args.rtol_max / 2**k
        ref = compute_reference(scaled(base, rtol))
        h, mach = (float(v) for v in ref.trajectory.z[-1, :2])
        row = {
            "rtol": rtol,
            "steps": len(ref.trajectory.t) - 1,
            "rhs_evaluations": ref.rhs_evaluations,
            "exact_calls": ref.exact_calls,
            "h_final_m": h,
            "mach_final": mach,
            "dh_pct": None,
            "dmach_pct": None,
        }
        if previous is not None:
            row["dh_pct"] = abs(previous["h_final_m"] - h) / abs(h) * 100
            row["dmach_pct"] = abs(previous["mach_final"] - mach) / abs(mach) * 100
            previous["converged"] = max(row["dh_pct"], row["dmach_pct"]) < CHANGE_LIMIT_PCT
        rows.append(row)
        previous = row
    default = next((r for r in rows if np.isclose(r["rtol"], base.integrator.rtol)), None)
    if args.json:
        print(json.dumps({"rows": rows, "default_rtol": base.integrator.rtol}))
        return 0
    print(
        f"{'rtol':>10} {'steps':>5} {'RHS':>5} {'exact':>6} {'h_final [m]':>12} "
        f"{'M_final':>9} {'halving dh %':>12} {'dM %':>9}  converged"
    )
    for r in rows:
        dh = "-" if r["dh_pct"] is None else f"{r['dh_pct']:.1e}"
        dm = "-" if r["dmach_pct"] is None else f"{r['dmach_pct']:.1e}"
        ok = {True: "yes", False: "no", None: "-"}[r.get("converged")]
        print(
            f"{r['rtol']:10.3g} {r['steps']:5d} {r['rhs_evaluations']:5d} "
            f"{r['exact_calls']:6d} {r['h_final_m']:12.3f} {r['mach_final']:9.6f} "
            f"{dh:>12} {dm:>9}  {ok}"
        )
    if default is not None:
        print(
            f"default rtol {base.integrator.rtol:g}: {default['rhs_evaluations']} RHS "
            f"evaluations, {default['exact_calls']} exact calls"
        )
    return 0
