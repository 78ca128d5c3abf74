"""``altraj bench policies``: does an incremental GP update policy keep the study's accuracy?

For each scenario, update policy (``surrogate.update_policy``) and seed, one sync gp
study in-process on the representative model to its configured stop: exact calls,
final error against the scenario's reference (the study's headline metric, with its
floor), calls to reach and stay below 0.1 / 0.01 / 0.001 %, the summed decision time
(update or refit: the iterations' ``fit_s``) and how many decisions re-optimised. The
seeds give the noise against which two policies are compared: a policy keeps the
accuracy when its calls-to-accuracy and final errors lie within the spread of
``refit`` (re-optimise every iteration, the paper) over the same seeds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

from altraj.bench.options import comma_list
from altraj.bench.timing import machine, machine_line, progress
from altraj.common.errors import UserError

DEFAULT_SCENARIOS = "example-ascent,long-ascent"
DEFAULT_POLICIES = "refit,every_k,gradient"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenarios", default=DEFAULT_SCENARIOS, help="comma-separated names")
    parser.add_argument("--policies", default=DEFAULT_POLICIES, help="comma-separated names")
    parser.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated study seeds")
    parser.add_argument("--budget", type=int, help="override the scenarios' call budget")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def one_study(config: Any, reference: Any) -> dict[str, Any]:
    """Run one study; the JSON-able row of the table."""
    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.reference import exact_model
    from altraj.orchestrator.study import Study

    study = Study(config, LocalEvaluator(exact_model(config).evaluate_point), reference=reference)
    summary = study.run()
    iterations = study.record.iterations
    return {
        "exact_calls": summary.exact_calls,
        "stop_reason": summary.stop_reason,
        "error_pct": (summary.error_history or [{}])[-1].get("error_pct"),
        "calls_to_accuracy": summary.calls_to_accuracy,
        "metric_floor": summary.metric_floor,
        "decision_update_s": sum(it.fit_s for it in iterations),
        "reoptimised": sum(bool(it.trajectory.attrs.get("reoptimised")) for it in iterations),
        "iterations": len(iterations),
    }


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator.config import parse_config
    from altraj.orchestrator.reference import cached_reference
    from altraj.orchestrator.scenarios import load_scenario

    scenarios = comma_list(args.scenarios, "--scenarios")
    policies = comma_list(args.policies, "--policies")
    try:
        seeds = [int(s) for s in comma_list(args.seeds, "--seeds")]
    except ValueError:
        raise UserError(f"--seeds: comma-separated integers, got {args.seeds!r}") from None
    rows = []
    with tempfile.TemporaryDirectory(prefix="altraj-policies-") as tmp:
        for scenario in scenarios:
            base = load_scenario(scenario)
            reference = cached_reference(base, Path(tmp))
            for policy in policies:
                for seed in seeds:
                    data = base.model_dump(mode="json")
                    data["surrogate"]["update_policy"] = policy
                    data["infill"].update(strategy="gp", mode="sync", seed=seed)
                    if args.budget is not None:
                        data["stop"]["budget"] = args.budget
                    config = parse_config(data, "bench policies")
                    row = {"scenario": scenario, "policy": policy, "seed": seed}
                    row.update(one_study(config, reference))
                    progress(
                        f"{scenario} {policy} seed {seed}: {row['exact_calls']} calls, "
                        f"error {row['error_pct']} %, update {row['decision_update_s']:.2f} s"
                    )
                    rows.append(row)
    info = machine()
    if args.json:
        print(json.dumps({"machine": info, "runs": rows, "summary": summarise(rows)}))
        return 0
    print(machine_line(info))
    print(table(summarise(rows)))
    return 0


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (scenario, policy): mean and range over seeds of calls, error, calls to 0.01 %,
    decision update time."""
    out = []
    keys = sorted({(r["scenario"], r["policy"]) for r in rows}, key=str)
    for scenario, policy in keys:
        group = [r for r in rows if r["scenario"] == scenario and r["policy"] == policy]
        to_001 = [(r["calls_to_accuracy"] or {}).get("0.01") for r in group]
        errors = [r["error_pct"] for r in group if r["error_pct"] is not None]
        out.append(
            {
                "scenario": scenario,
                "policy": policy,
                "seeds": len(group),
                "calls": [r["exact_calls"] for r in group],
                "calls_to_0.01pct": to_001,
                "error_pct": errors,
                "error_pct_median": statistics.median(errors) if errors else None,
                "update_s_total": sum(r["decision_update_s"] for r in group),
                "reoptimised": sum(r["reoptimised"] for r in group),
                "iterations": sum(r["iterations"] for r in group),
            }
        )
    return out


def table(summary: list[dict[str, Any]]) -> str:
    lines = [
        f"{'scenario':26s} {'policy':9s} {'calls (per seed)':28s} {'to 0.01 %':24s} "
        f"{'median err %':>12s} {'update s':>9s} {'reopt/iters':>11s}"
    ]
    for s in summary:
        lines.append(
            f"{s['scenario']:26s} {s['policy']:9s} {s['calls']!s:28s} "
            f"{s['calls_to_0.01pct']!s:24s} {s['error_pct_median'] or float('nan'):12.2e} "
            f"{s['update_s_total']:9.2f} {s['reoptimised']:>5d}/{s['iterations']:<5d}"
        )
    return "\n".join(lines)
