"""``altraj reference``: the direct RK45 trajectory with the exact model in the loop."""

from __future__ import annotations

import argparse
import sys

from altraj.common.errors import UserError
from altraj.orchestrator.commands.common_args import (
    add_config_argument,
    config_from_args,
    print_json,
)
from altraj.worker.adapters.spec import add_adapter_arguments, spec_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    add_adapter_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--out", metavar="FILE.h5", help="write the trajectory to HDF5")
    parser.add_argument("--plot", metavar="FILE.png", help="plot the trajectory (needs matplotlib)")


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator.evaluator import AdapterProvider, ExactModelError
    from altraj.orchestrator.reference import compute_reference, save_reference, state_summary

    config = config_from_args(args)
    spec = spec_from_args(args)
    if spec.name == "representative" and not spec.options:
        ref = compute_reference(config)  # the scenario's own vehicle
    else:
        adapter = spec.build()
        try:
            ref = compute_reference(config, exact=AdapterProvider(adapter, 3))
        except ExactModelError as exc:
            raise UserError(str(exc)) from None
        finally:
            adapter.close()
    ref.trajectory.attrs["adapter"] = spec.identity
    traj = ref.trajectory
    summary = {
        "exact_calls": ref.exact_calls,
        "rhs_evaluations": ref.rhs_evaluations,
        "steps": len(traj.t) - 1,
        "wall_s": ref.wall_s,
        "t_final": float(traj.t[-1]),
        "status": ref.status,
        "rtol": traj.attrs["rtol"],
        "production_exact_calls": ref.production_exact_calls,
        "metric_floor": ref.floor,
        "initial": state_summary(traj.t, traj.states, traj.z, 0),
        "final": state_summary(traj.t, traj.states, traj.z, -1),
    }
    if args.out:
        save_reference(args.out, ref, config)
    if args.plot:
        from altraj.orchestrator.plots import plot_reference

        plot_reference(traj, args.plot)
    summary["out"], summary["plot"] = args.out, args.plot
    if args.json:
        print_json(summary)
    else:
        i, f = summary["initial"], summary["final"]
        print(
            f"reference: {summary['steps']} steps, {ref.rhs_evaluations} RHS evaluations, "
            f"{ref.exact_calls} exact calls at rtol {traj.attrs['rtol']:.3g}, "
            f"{ref.wall_s:.2f} s wall; ended by {ref.status}\n"
            f"  production tolerances: {ref.production_exact_calls} exact calls; metric floor "
            f"(production vs reference) {ref.floor['error_pct']:.2e} %\n"
            f"  t = {i['t_s']:.1f} s: h = {i['h_m'] / 1e3:.2f} km, M = {i['mach']:.3f}, "
            f"gamma = {i['gamma_deg']:.2f} deg, m = {i['mass_kg']:.1f} kg\n"
            f"  t = {f['t_s']:.1f} s: h = {f['h_m'] / 1e3:.2f} km, M = {f['mach']:.3f}, "
            f"gamma = {f['gamma_deg']:.2f} deg, m = {f['mass_kg']:.1f} kg",
            file=sys.stdout,
        )
        for label, path in (("trajectory", args.out), ("plot", args.plot)):
            if path:
                print(f"  {label}: {path}")
    return 0
