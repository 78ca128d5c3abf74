"""``altraj bench robustness [--config F | --scenario N]``: the paper's Sec. 4.4
(Fig. 13) and the headline "calls to accuracy" on any scenario.

For each of ``--reps`` seeds (initial DoEs) and each strategy:

* ``gp``, ``goal`` and ``random``: one study with ``stop.rule = "budget"`` to ``--budget``
  exact calls; its ``error_history`` (the exact calls when each iteration's
  surrogate was fitted, and its errors against the reference: docs/benchmarks.md,
  "Accuracy") is the run's curve;
* ``none``: for every checkpoint size, a fresh adapted-LHS DoE of that size with
  the seed, fitted once (strategy ``none``, budget = size): one point per size;
* ``gp-stagnation`` (unless ``--no-stagnation``): gp with the default stagnation
  rule, for the calls and the error at the stop (not part of the curves);
* ``oracle`` (only when named in ``--strategies``): the greedy oracle bound of
  :mod:`altraj.bench.oracle` (exact outputs at every candidate, the pick of least true
  trajectory error after a fixed-hyperparameter fantasy; one point per iteration),
  budget-stopped like gp; its curve points also carry ``fantasy_pct``.

Seeds ``--first-seed`` .. ``--first-seed + --reps - 1`` (held-out seeds: a later range).

Per run, ``calls_to_accuracy`` (:func:`~altraj.orchestrator.core.metrics.calls_to_accuracy`:
exact calls to get and stay below 0.1, 0.01, 0.001 % of the larger of the altitude
and Mach mean errors). Per strategy and level, the median and quartiles over
**all** seeds, a seed that never reached the level counting as more than its
budget: a quantile is null when it falls on such seeds ("not reached").

Curves at the checkpoints (the Fig. 13 analogue): a run's value at c is the error of
its last iteration with calls <= c, and only if the run was still going at c (its
last iteration had >= c calls): a study that stopped contributes nothing past its
stop, and no checkpoint beyond the budget is shown. Median and quartiles are over
the runs that contribute; their count is stored (``n_<strategy>``) and printed.

The direct baseline: the scenario's direct RK45 runs over a tolerance sweep
(``--rtols``, the same as ``altraj bench tolerance``), exact calls against the same
error; the cheapest below each level is the fair "x times fewer calls" baseline.
Every table and the plot state the metric's floor (the production-tolerance direct
run against the tight reference): figures below it are not claims.

Writes ``DIR/robustness.json`` (the schema of docs/report.md plus the raw curves,
calls to accuracy, the direct sweep, the floor and the reference counts),
``DIR/robustness.csv`` (one row per iteration of every run) and, with ``--plot``,
``DIR/robustness.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from altraj.bench.timing import format_table, machine, machine_line, progress
from altraj.bench.tolerance import DEFAULT_RTOLS, sweep_factors, sweep_table, tolerance_study
from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.core.metrics import ACCURACY_LEVELS_PCT, accuracy_key, calls_to_accuracy
from altraj.orchestrator.store import TrajectoryArrays

ORACLE = "oracle"
"""The greedy oracle bound (:mod:`altraj.bench.oracle`): only when asked for."""
CURVE_STRATEGIES = ("gp", "goal", "random", "none", ORACLE)
DEFAULT_STRATEGIES = ("gp", "goal", "random", "none")
STAGNATION = "gp-stagnation"
TABLE_CALLS = (50, 75, 100, 150, 200, 250)
DEFAULT_CHECKPOINTS = "20,30,40,50,75,100,150,200,250"
ERROR_KEYS = (("alt_pct", "alt"), ("mach_pct", "mach"), ("error_pct", "error"))
"""(curve key, summary prefix): altitude, Mach and the headline (their maximum)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--reps", type=int, default=20, help="seeds (initial DoEs)")
    parser.add_argument(
        "--first-seed", type=int, default=0, help="the first seed (held-out seeds: e.g. 10)"
    )
    parser.add_argument("--budget", type=int, default=250, help="exact calls per gp/random run")
    parser.add_argument(
        "--checkpoints",
        default=DEFAULT_CHECKPOINTS,
        help="comma-separated exact-call counts the runs are compared at (<= --budget)",
    )
    parser.add_argument(
        "--rtols", default=DEFAULT_RTOLS, help="rtol values of the direct baseline sweep"
    )
    parser.add_argument(
        "--strategies",
        default=",".join(DEFAULT_STRATEGIES),
        help="comma-separated subset of "
        + ",".join(CURVE_STRATEGIES)
        + f" ({ORACLE}: the greedy oracle bound, altraj.bench.oracle)",
    )
    parser.add_argument(
        "--no-stagnation", action="store_true", help="skip the gp runs with the stagnation rule"
    )
    parser.add_argument("--out", default="robustness", metavar="DIR", help="output directory")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--plot", action="store_true", help="also write DIR/robustness.png")


# --------------------------------------------------------------------------- one task


@dataclass(frozen=True)
class Task:
    """One (strategy, seed) run; ``strategy`` is one of CURVE_STRATEGIES or STAGNATION."""

    strategy: str
    seed: int
    budget: int
    checkpoints: tuple[int, ...]


def task_config(base: StudyConfig, strategy: str, seed: int, rule: str, budget: int) -> StudyConfig:
    """The base config with the strategy, seed, stop rule and budget of one run."""
    data = base.model_dump(mode="json")
    data["infill"].update(strategy=strategy, seed=seed)
    data["stop"].update(rule=rule, budget=budget)
    return parse_config(data, "robustness task")


def _study_points(
    config: StudyConfig, reference: TrajectoryArrays, oracle: bool = False
) -> tuple[list[dict], Any]:
    """Run one in-process study; (its curve: calls and errors per iteration, the summary).
    ``oracle``: the loop's strategy replaced by the greedy oracle (altraj.bench.oracle);
    then each curve point also has ``fantasy_pct``, the oracle's fantasy error (fixed
    hyperparameters) of the pick that led to it."""
    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.reference import exact_model
    from altraj.orchestrator.study import Study

    exact = exact_model(config)
    study = Study(
        config,
        LocalEvaluator(exact.evaluate_point, max_attempts=config.failures.max_attempts),
        reference=reference,
    )
    picks = None
    if oracle:
        from altraj.bench.oracle import OracleInfill

        assert study.metric is not None  # a reference was given
        picks = OracleInfill(config, exact, reference, study.metric, study.record.ok_arrays)
        study.strategy = picks
    summary = study.run()
    curve = [
        {
            "calls": h["calls"],
            "alt_pct": h["alt_mean_pct"],
            "mach_pct": h["mach_mean_pct"],
            "error_pct": h["error_pct"],
        }
        for h in summary.error_history or []
    ]
    if picks is not None:
        fantasy = {p["n"] + 1: p["error_pct"] for p in picks.predicted}
        for point in curve:
            if point["calls"] in fantasy:
                point["fantasy_pct"] = fantasy[point["calls"]]
    return curve, summary


def run_task(task: Task, config_json: str, reference: TrajectoryArrays) -> dict[str, Any]:
    """Run one task in a worker process; returns its raw curve, the calls it ran to
    (``last_calls``), its calls to accuracy and, for gp-stagnation, its stop."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)  # the pool already uses every core
    base = parse_config(json.loads(config_json), "robustness config")
    start = time.perf_counter()
    stop: dict[str, Any] = {}
    if task.strategy == "none":
        curve = []
        for size in task.checkpoints:
            config = task_config(base, "none", task.seed, "budget", size)
            curve += _study_points(config, reference)[0]
        last_calls = max(task.checkpoints)
    else:
        gp_like = "gp" if task.strategy in (STAGNATION, ORACLE) else task.strategy
        rule = "stagnation" if task.strategy == STAGNATION else "budget"
        config = task_config(base, gp_like, task.seed, rule, task.budget)
        curve, summary = _study_points(config, reference, oracle=task.strategy == ORACLE)
        last_calls = summary.exact_calls
        stop = {
            "calls": summary.exact_calls,
            "iterations": summary.iterations,
            "reason": summary.stop_reason,
            "alt_pct": curve[-1]["alt_pct"],
            "mach_pct": curve[-1]["mach_pct"],
        }
    return {
        "strategy": task.strategy,
        "seed": task.seed,
        "curve": curve,
        "last_calls": last_calls,
        "calls_to_accuracy": calls_to_accuracy(
            [p["calls"] for p in curve], [p["error_pct"] for p in curve]
        ),
        "stop": stop,
        "wall_s": time.perf_counter() - start,
    }


# --------------------------------------------------------------------------- aggregation


def on_checkpoints(
    curve: list[dict], checkpoints: list[int], key: str, last_calls: int | None = None
) -> list[float]:
    """``key`` of the last curve point with calls <= each checkpoint; NaN before the
    first point and past ``last_calls`` (default: the curve's last calls), where the
    run had stopped: nothing is shown that was not computed."""
    end = curve[-1]["calls"] if last_calls is None and curve else last_calls
    values = []
    for c in checkpoints:
        before = [p[key] for p in curve if p["calls"] <= c]
        values.append(before[-1] if before and end is not None and c <= end else math.nan)
    return values


def _quantile(values: np.ndarray, q: float) -> list[float | None]:
    """Quantile q (0-100) over axis 0 ignoring NaN; None where every value is NaN."""
    out = []
    for column in values.T:
        finite = column[~np.isnan(column)]
        out.append(float(np.percentile(finite, q)) if finite.size else None)
    return out


def quartile_fields(values: np.ndarray, prefix: str) -> dict[str, list[float | None]]:
    """{prefix_median, prefix_q25, prefix_q75} over the rows (seeds) of values (seeds, k)."""
    return {
        f"{prefix}_median": _quantile(values, 50.0),
        f"{prefix}_q25": _quantile(values, 25.0),
        f"{prefix}_q75": _quantile(values, 75.0),
    }


def strategy_summary(runs: list[dict], checkpoints: list[int]) -> dict[str, Any]:
    """The docs/report.md fields of one strategy (altitude, Mach and headline error
    quartiles at the checkpoints over the runs still going there), the count of those
    runs per checkpoint (``n_at``) and the calls-to-accuracy quartiles."""
    out: dict[str, Any] = {"calls": checkpoints, "n_runs": len(runs)}
    n_at = np.zeros(len(checkpoints), dtype=int)
    for key, prefix in ERROR_KEYS:
        values = np.array(
            [on_checkpoints(r["curve"], checkpoints, key, r.get("last_calls")) for r in runs],
            float,
        ).reshape(len(runs), len(checkpoints))
        out.update(quartile_fields(values, prefix))
        n_at = np.sum(~np.isnan(values), axis=0)
    out["n_at"] = n_at.tolist()
    out["calls_to_accuracy"] = accuracy_quartiles(runs)
    return out


def accuracy_quartiles(runs: list[dict]) -> dict[str, dict[str, Any]]:
    """Per level: median, q25, q75 of the runs' calls to accuracy over all runs, a run
    that never reached the level counting as infinitely many calls (so a quantile that
    falls on such runs is None), and how many reached it. The quantiles are order
    statistics (numpy's "lower" method: always one run's value, never interpolated
    towards an unreached run)."""
    out: dict[str, dict[str, Any]] = {}
    for level in ACCURACY_LEVELS_PCT:
        key = accuracy_key(level)
        calls = np.array(
            [
                math.inf if r["calls_to_accuracy"][key] is None else r["calls_to_accuracy"][key]
                for r in runs
            ],
            float,
        )
        fields: dict[str, Any] = {"reached": int(np.isfinite(calls).sum()), "runs": len(runs)}
        for name, q in (("median", 50.0), ("q25", 25.0), ("q75", 75.0)):
            value = float(np.percentile(calls, q, method="lower")) if calls.size else math.inf
            fields[name] = value if math.isfinite(value) else None
        out[key] = fields
    return out


def stagnation_summary(runs: list[dict]) -> dict[str, Any]:
    """Calls and errors at the stagnation stop: median and 25 / 75 % over seeds, per run."""
    out: dict[str, Any] = {"n_runs": len(runs)}
    for key in ("calls", "alt_pct", "mach_pct"):
        values = np.array([[r["stop"][key]] for r in runs], float).reshape(len(runs), 1)
        out.update({k: v[0] for k, v in quartile_fields(values, key).items()})
    out["reasons"] = sorted({r["stop"]["reason"] for r in runs})
    out["runs"] = [{"seed": r["seed"], **r["stop"]} for r in runs]
    return out


# --------------------------------------------------------------------------- driver


def parse_checkpoints(text: str, budget: int) -> list[int]:
    """'20,30,50' -> [20, 30, 50], sorted, distinct and <= budget; ValueError on a bad
    entry or when none is left."""
    values = sorted({int(v) for v in text.split(",") if v.strip()})
    if not values or values[0] < 2:
        raise ValueError(f"--checkpoints: need positive call counts >= 2, got {text!r}")
    kept = [v for v in values if v <= budget]
    if not kept:
        raise ValueError(f"--checkpoints: none of {text!r} is within the budget {budget}")
    return kept


def make_tasks(
    reps: int,
    budget: int,
    checkpoints: list[int],
    strategies: list[str],
    stagnation: bool,
    first_seed: int = 0,
) -> list[Task]:
    """Every (strategy, seed) task for seeds first_seed .. first_seed + reps - 1, the
    slowest kinds first so the pool ends evenly."""
    sizes = tuple(c for c in checkpoints if c <= budget)
    order = [s for s in (ORACLE, "none", "gp", "goal", "random") if s in strategies]
    if stagnation:
        order.append(STAGNATION)
    seeds = range(first_seed, first_seed + reps)
    return [Task(s, seed, budget, sizes) for s in order for seed in seeds]


def run_pool(
    tasks: list[Task], config_json: str, reference: TrajectoryArrays, workers: int
) -> list[dict]:
    """Run the tasks in a process pool, one progress line per finished task."""
    start = time.perf_counter()
    results: list[dict] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures: dict[Future, Task] = {
            pool.submit(run_task, t, config_json, reference): t for t in tasks
        }
        for k, future in enumerate(as_completed(futures), 1):
            task = futures[future]
            elapsed = time.perf_counter() - start
            eta = elapsed / k * (len(tasks) - k)
            try:
                result = future.result()
            except Exception as exc:  # one broken run must not lose the others
                progress(f"[{k}/{len(tasks)}] {task.strategy} seed {task.seed} FAILED: {exc}")
                continue
            results.append(result)
            last = result["curve"][-1]
            reached = result["calls_to_accuracy"]
            progress(
                f"[{k}/{len(tasks)}] {task.strategy:13s} seed {task.seed:2d}: "
                f"{last['calls']:3d} calls, error {last['error_pct']:.2e} %, to 0.1/0.01/0.001 %: "
                f"{'/'.join('-' if v is None else str(v) for v in reached.values())} "
                f"({result['wall_s']:.0f} s)  elapsed {elapsed:.0f} s, ETA {eta:.0f} s"
            )
    return sorted(results, key=lambda r: (r["strategy"], r["seed"]))


def reference_counts(reference: TrajectoryArrays) -> dict[str, Any]:
    """The direct reference's cost, from the attributes compute_reference stores."""
    attrs = reference.attrs
    return {
        "reference_rhs_evaluations": int(attrs["rhs_evaluations"]),
        "reference_exact_calls": int(attrs["exact_calls"]),
        "reference_steps": len(reference.t),
        "reference_wall_s": float(attrs["wall_s"]),
        "reference_rtol": attrs.get("rtol"),
        "production_exact_calls": attrs.get("production_exact_calls"),
    }


def baseline_ratios(
    strategies: dict[str, Any], cheapest: dict[str, int | None]
) -> dict[str, dict[str, float | None]]:
    """Per strategy and level: the cheapest direct run's exact calls over the strategy's
    median calls to accuracy (None where either is missing)."""
    out: dict[str, dict[str, float | None]] = {}
    for name, s in strategies.items():
        out[name] = {}
        for key, fields in s["calls_to_accuracy"].items():
            direct, median = cheapest.get(key), fields["median"]
            out[name][key] = None if direct is None or not median else direct / median
    return out


def build_document(
    results: list[dict],
    checkpoints: list[int],
    reference: TrajectoryArrays,
    direct: dict[str, Any],
    args: Any,
) -> dict[str, Any]:
    """The robustness.json object."""

    def of(strategy: str) -> list[dict]:
        return [r for r in results if r["strategy"] == strategy]

    strategies = {s: strategy_summary(of(s), checkpoints) for s in CURVE_STRATEGIES if of(s)}
    return {
        "strategies": strategies,
        **reference_counts(reference),
        "metric_floor": direct["metric_floor"],
        "direct": direct,
        "ratio_to_cheapest_direct": baseline_ratios(strategies, direct["cheapest_direct"]),
        "stagnation": stagnation_summary(of(STAGNATION)) if of(STAGNATION) else None,
        "settings": {
            "reps": args.reps,
            "first_seed": getattr(args, "first_seed", 0),
            "budget": args.budget,
            "checkpoints": checkpoints,
            "scenario": getattr(args, "scenario", None),
            "config": getattr(args, "config", None),
            "headline": "max(altitude, Mach) mean relative error [%]",
            "median": "calls to accuracy: over all seeds, unreached = more than the budget; "
            "curves: over the runs still going at each call count",
        },
        "machine": machine(),
        "runs": results,
    }


def write_csv(path: Path, results: list[dict]) -> None:
    """One row per curve point: strategy, seed, calls, alt_pct, mach_pct, error_pct."""
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["strategy", "seed", "calls", "alt_pct", "mach_pct", "error_pct"])
        for r in results:
            for p in r["curve"]:
                writer.writerow(
                    [
                        r["strategy"],
                        r["seed"],
                        p["calls"],
                        p["alt_pct"],
                        p["mach_pct"],
                        p["error_pct"],
                    ]
                )


def write_plot(doc: dict[str, Any], png_path: Path) -> None:
    """The Fig. 13 analogue: the headline error against exact calls, median and 25-75 %
    band per strategy over the runs still going, the direct baseline sweep, the accuracy
    levels and the metric's floor."""
    from altraj.orchestrator.plots import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    for k, (name, s) in enumerate(doc["strategies"].items()):
        calls = np.array(s["calls"], float)
        med, lo, hi = (
            np.array([np.nan if v is None else v for v in s[f"error_{q}"]], float)
            for q in ("median", "q25", "q75")
        )
        ax.plot(calls, med, "o-", color=f"C{k}", label=f"{name} (median, n = {s['n_runs']})")
        ax.fill_between(calls, lo, hi, color=f"C{k}", alpha=0.2)
    rows = doc["direct"]["rows"]
    ax.plot(
        [r["exact_calls"] for r in rows],
        [r["error_pct"] for r in rows],
        "k^",
        label="direct RK45, tolerance sweep",
    )
    floor = doc["metric_floor"]["error_pct"]
    ax.axhline(floor, color="k", ls="--", lw=1, label=f"metric floor {floor:.1e} %")
    for level in ACCURACY_LEVELS_PCT:
        ax.axhline(level, color="grey", ls=":", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("exact calls")
    ax.set_ylabel("max of altitude and Mach mean relative error [%]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    where = doc["settings"].get("scenario") or doc["settings"].get("config") or "example ascent"
    ax.set_title(
        f"{where}: error vs exact calls, median and 25-75 % over seeds\n"
        f"(tight reference: {doc['reference_exact_calls']} exact calls; production direct "
        f"run: {doc['production_exact_calls']} exact calls)",
        fontsize=9,
    )
    save_figure(fig, png_path)


def _cell(median: float | None, q25: float | None, q75: float | None) -> str:
    if median is None:
        return "-"
    lo = "-" if q25 is None else f"{q25:.3g}"
    hi = "not reached" if q75 is None else f"{q75:.3g}"
    return f"{median:.3g} [{lo}, {hi}]"


def accuracy_table(doc: dict[str, Any]) -> str:
    """Calls to accuracy per strategy: median [25 %, 75 %] (reached / runs), the
    cheapest direct run, and the ratio; levels below the floor marked."""
    floor = doc["metric_floor"]["error_pct"]
    keys = [accuracy_key(level) for level in ACCURACY_LEVELS_PCT]
    headers = ["exact calls to stay below"] + [
        f"{k} %" + (" (below floor)" if float(k) < floor else "") for k in keys
    ]
    rows = []
    for name, s in doc["strategies"].items():
        cells = []
        for k in keys:
            f = s["calls_to_accuracy"][k]
            ratio = doc["ratio_to_cheapest_direct"][name][k]
            extra = "" if ratio is None else f", {ratio:.3g}x fewer"
            cells.append(
                f"{_cell(f['median'], f['q25'], f['q75'])} ({f['reached']}/{f['runs']}{extra})"
            )
        rows.append([name, *cells])
    cheapest = doc["direct"]["cheapest_direct"]
    rows.append(
        ["cheapest direct RK45", *("-" if cheapest[k] is None else str(cheapest[k]) for k in keys)]
    )
    return format_table(headers, rows)


def results_table(doc: dict[str, Any]) -> str:
    """Median [25 %, 75 %] of the headline error at the table's call counts per strategy
    (Markdown), with the number of runs still going there."""
    checkpoints = doc["settings"]["checkpoints"]
    columns = [c for c in TABLE_CALLS if c in checkpoints] or checkpoints
    rows = []
    for strategy, s in doc["strategies"].items():
        cells = []
        for c in columns:
            k = s["calls"].index(c)
            cell = _cell(*(s[f"error_{q}"][k] for q in ("median", "q25", "q75")))
            cells.append(f"{cell} (n={s['n_at'][k]})")
        rows.append([f"{strategy} [%]", *cells])
    return format_table(["max(alt, Mach) error", *(f"{c} exact calls" for c in columns)], rows)


def stagnation_table(stag: dict[str, Any] | None) -> str:
    """GP with the stagnation rule: calls and errors at the stop, median [IQR]."""
    if stag is None:
        return "(no stagnation runs)"
    rows = [
        [name, _cell(stag[f"{key}_median"], stag[f"{key}_q25"], stag[f"{key}_q75"])]
        for key, name in (
            ("calls", "exact calls at stop"),
            ("alt_pct", "altitude error [%]"),
            ("mach_pct", "Mach error [%]"),
        )
    ]
    rows.append(["stop reasons", ", ".join(stag["reasons"])])
    return format_table(["gp, stagnation rule", "median [25 %, 75 %]"], rows)


def run(args: argparse.Namespace) -> int:
    from altraj.common.errors import UserError
    from altraj.orchestrator.reference import cached_reference

    try:
        checkpoints = parse_checkpoints(args.checkpoints, args.budget)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    unknown = sorted(set(strategies) - set(CURVE_STRATEGIES))
    if unknown or not strategies:
        raise UserError(f"--strategies: choose among {', '.join(CURVE_STRATEGIES)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = config_from_args(args)
    reference = cached_reference(config, out)
    direct = tolerance_study(config, sweep_factors(args.rtols, config.integrator.rtol), 0.1)
    counts = reference_counts(reference)
    tasks = make_tasks(
        args.reps, args.budget, checkpoints, strategies, not args.no_stagnation, args.first_seed
    )
    progress(
        f"reference: {counts['reference_exact_calls']} exact calls (tight), production "
        f"direct run {counts['production_exact_calls']}; {len(tasks)} tasks on "
        f"{args.workers} worker(s)"
    )
    results = run_pool(tasks, config.model_dump_json(), reference, args.workers)
    doc = build_document(results, checkpoints, reference, direct, args)
    json_path = out / "robustness.json"
    json_path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    write_csv(out / "robustness.csv", results)
    written = [json_path, out / "robustness.csv"]
    if args.plot:
        write_plot(doc, out / "robustness.png")
        written.append(out / "robustness.png")
    floor = doc["metric_floor"]
    print(machine_line(doc["machine"]))
    print(
        f"reference: {counts['reference_exact_calls']} exact calls at rtol "
        f"{counts['reference_rtol']:.3g}; production direct run "
        f"{counts['production_exact_calls']} exact calls; metric floor (production vs "
        f"reference): altitude {floor['alt_mean_pct']:.2e} %, Mach {floor['mach_mean_pct']:.2e} %, "
        f"max {floor['error_pct']:.2e} %\n"
    )
    print(
        "calls to accuracy: median [25 %, 75 %] over all seeds, a seed that never got "
        "there counts as more than the budget (reached/runs, ratio to the cheapest direct run)"
    )
    print(accuracy_table(doc) + "\n")
    print("direct baseline (tolerance sweep):")
    print(sweep_table(direct["rows"]) + "\n")
    print("error at fixed exact calls: median [25 %, 75 %] over the runs still going (n)")
    print(results_table(doc) + "\n")
    print(stagnation_table(doc["stagnation"]) + "\n")
    print("\n".join(str(p) for p in written))
    return 0
