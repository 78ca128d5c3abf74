"""``altraj adapter check``: evaluate one point through an adapter exactly as a worker
would (same options, context, timeout and failure classes) and say what happened.

Prints the outputs and diagnostics, or the failure class, message and log tail; the
wall time; the job directory (command adapter); and whether the result passes the
study's plausibility bounds. Exit status 0 on success, 1 on a failed or implausible
evaluation, 2 on a configuration error.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

from altraj.common.domain import N_Z, Y_NAMES, Z_NAMES
from altraj.common.errors import UserError
from altraj.orchestrator.commands.common_args import add_config_argument, print_json
from altraj.orchestrator.config import StudyConfig
from altraj.worker.adapters.base import AdapterFailure, split_output
from altraj.worker.adapters.spec import add_adapter_arguments, spec_from_args

JOB_ID = "check"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    check = sub.add_parser("check", help="evaluate one point as a worker would")
    add_adapter_arguments(check)
    add_config_argument(check)
    check.add_argument(
        "--point",
        metavar="h,M,alpha,delta,far,m",
        help="z: altitude [m], Mach, alpha [deg], delta [deg], far, propellant [kg] "
        "(default: the scenario's initial condition, delta mid-range)",
    )
    check.add_argument("--cost", type=float, metavar="SECONDS", help="adapter cost_s option")
    check.add_argument("--cores-per-job", type=int, default=1, metavar="N", help="$cores")
    check.add_argument("--job-timeout", type=float, metavar="SECONDS", help="as for a worker")
    check.add_argument("--attempt", type=int, default=1, metavar="K", help="attempt number")
    check.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def initial_point(config: StudyConfig) -> np.ndarray:
    """z at t = 0 of the scenario: alpha = pitch command - flight-path angle; the trim
    elevator is not known before a trim, so delta is the middle of its range."""
    i = config.initial
    alpha = config.control.pitch_deg[0] - i.gamma_deg
    delta = float(np.mean(config.domain.delta_deg))
    far = config.control.far[0]
    return np.array([i.altitude_m, i.mach, alpha, delta, far, config.initial_propellant_kg])


def parse_point(text: str) -> np.ndarray:
    """``h,M,alpha,delta,far,m`` -> z (6,), or a one-line UserError."""
    try:
        z = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise UserError(f"--point {text!r}: expected {N_Z} numbers separated by commas") from None
    if z.shape != (N_Z,) or not np.isfinite(z).all():
        raise UserError(f"--point {text!r}: expected {N_Z} finite numbers ({', '.join(Z_NAMES)})")
    return z


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator.config import load_config
    from altraj.orchestrator.core.plausibility import bounds_with_overrides, default_bounds
    from altraj.worker.adapters.casefiles import workdir_name
    from altraj.worker.service import build_adapter, check_job_limits

    config = load_config(args.config)
    z = parse_point(args.point) if args.point else initial_point(config)
    check_job_limits(args.cores_per_job, args.job_timeout)
    spec = spec_from_args(args, **({} if args.cost is None else {"cost_s": args.cost}))
    adapter = build_adapter(
        spec, cores=args.cores_per_job, job_timeout_s=args.job_timeout, worker_id=JOB_ID
    )
    report: dict[str, Any] = {
        "adapter": spec.identity,
        "z": dict(zip(Z_NAMES, z.tolist(), strict=True)),
    }
    start = time.perf_counter()
    try:
        out = adapter.evaluate(z, job_id=JOB_ID, attempt=args.attempt)
        y, diagnostics = split_output(out)
        report |= {"ok": True, "y": dict(zip(Y_NAMES, y.tolist(), strict=True))}
        report["diagnostics"] = diagnostics
    except AdapterFailure as exc:
        report |= {"ok": False, "failure_class": str(exc.failure_class), "message": exc.message}
        report["log_tail"] = exc.log_tail
    finally:
        report["wall_s"] = time.perf_counter() - start
        adapter.close()
    if spec.name == "command":
        from altraj.worker.adapters.command import CommandOptions

        root = spec.options.get("workdir_root", CommandOptions.model_fields["workdir_root"].default)
        path = spec.base_dir / os.path.expandvars(str(root)) / workdir_name(JOB_ID, args.attempt)
        report["job_dir"] = str(path) if path.exists() else f"{path} (deleted after success)"
    p = config.plausibility
    if report["ok"]:
        bounds = bounds_with_overrides(
            default_bounds(config.domain.to_domain(), config.vehicle.reference_area_m2),
            (p.cd, p.cl, p.cm, p.mdot_air_kg_s),
        )
        reason = bounds.violation(y)
        report["plausible"] = reason is None
        if reason:
            report["message"] = reason
    if args.json:
        print_json(report)
    else:
        _print(report)
    return 0 if report["ok"] and report.get("plausible", True) else 1


def _print(report: dict[str, Any]) -> None:
    z = ", ".join(f"{k} {v:.6g}" for k, v in report["z"].items())
    print(f"adapter  {report['adapter']}\npoint    {z}")
    if report["ok"]:
        print("outputs  " + ", ".join(f"{k} {v:.9g}" for k, v in report["y"].items()))
        if report["diagnostics"]:
            print("diagnostics " + ", ".join(f"{k} {v}" for k, v in report["diagnostics"].items()))
        verdict = "ok" if report["plausible"] else report["message"]
        print(f"plausibility {verdict}")
    else:
        print(f"FAILED   {report['failure_class']}: {report['message']}")
        if report["log_tail"]:
            print(
                "log tail:\n" + "\n".join("  " + line for line in report["log_tail"].splitlines())
            )
    print(f"wall     {report['wall_s']:.3f} s")
    if "job_dir" in report:
        print(f"job dir  {report['job_dir']}")
