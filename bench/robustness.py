"""``altraj bench robustness``: the paper's Sec. 4.4 (Fig. 13) on the example ascent.

For each of ``--reps`` seeds (initial DoEs) and each strategy:

* ``gp``, ``goal`` and ``random``: one study with ``stop.rule = "budget"`` to ``--budget``
  exact calls; after every iteration the calls and the mean relative errors [%] of
  altitude and Mach against the reference (the ``alt_mean_pct`` / ``mach_mean_pct``
  attributes of the iteration's trajectory) form the run's curve;
* ``none``: for every checkpoint size, a fresh adapted-LHS DoE of that size with
  the seed, fitted once (strategy ``none``, budget = size): one point per size;
* ``gp-stagnation``: gp with the default stagnation rule, for the calls and the
  error at the stop (not part of the Fig. 13 curves).

Each curve is read at the checkpoints as the error of the last iteration with
calls <= checkpoint (a study that stopped early, e.g. "exhausted", holds its last
value); then median and 25 / 75 % quantiles over seeds per strategy. The (strategy,
seed) tasks run in a process pool; the reference is computed once and passed on.

Writes ``DIR/robustness.json`` (the schema of docs/report.md plus the raw curves,
the stagnation-stop statistics and the reference counts), ``DIR/robustness.csv``
(one row per iteration of every run) and, with ``--plot``, ``DIR/robustness.png``.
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
from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.store import TrajectoryArrays

CURVE_STRATEGIES = ("gp", "goal", "random", "none")
STAGNATION = "gp-stagnation"
TABLE_CALLS = (50, 75, 100, 150, 200)
DEFAULT_CHECKPOINTS = "20,30,40,50,75,100,150,200,250"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--reps", type=int, default=20, help="seeds (initial DoEs)")
    parser.add_argument("--budget", type=int, default=250, help="exact calls per gp/random run")
    parser.add_argument(
        "--checkpoints",
        default=DEFAULT_CHECKPOINTS,
        help="comma-separated exact-call counts the runs are compared at",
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


def _study_points(config: StudyConfig, reference: TrajectoryArrays) -> tuple[list[dict], Any]:
    """Run one in-process study; (its curve: calls and errors per iteration, the summary)."""
    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.reference import exact_model
    from altraj.orchestrator.study import Study

    study = Study(
        config,
        LocalEvaluator(
            exact_model(config).evaluate_point, max_attempts=config.failures.max_attempts
        ),
        reference=reference,
    )
    summary = study.run()
    curve = [
        {
            "calls": it.n_calls,
            "alt_pct": float(it.trajectory.attrs["alt_mean_pct"]),
            "mach_pct": float(it.trajectory.attrs["mach_mean_pct"]),
        }
        for it in study.record.iterations
    ]
    return curve, summary


def run_task(task: Task, config_json: str, reference: TrajectoryArrays) -> dict[str, Any]:
    """Run one task in a worker process; returns its raw curve and stop (JSON-able)."""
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
    else:
        gp_like = "gp" if task.strategy == STAGNATION else task.strategy
        rule = "stagnation" if task.strategy == STAGNATION else "budget"
        config = task_config(base, gp_like, task.seed, rule, task.budget)
        curve, summary = _study_points(config, reference)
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
        "stop": stop,
        "wall_s": time.perf_counter() - start,
    }


# --------------------------------------------------------------------------- aggregation


def on_checkpoints(curve: list[dict], checkpoints: list[int], key: str) -> list[float]:
    """``key`` of the last curve point with calls <= each checkpoint; NaN before the first."""
    values = []
    for c in checkpoints:
        before = [p[key] for p in curve if p["calls"] <= c]
        values.append(before[-1] if before else math.nan)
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
    """The docs/report.md fields of one strategy, plus the number of runs."""
    out: dict[str, Any] = {"calls": checkpoints, "n_runs": len(runs)}
    for key, prefix in (("alt_pct", "alt"), ("mach_pct", "mach")):
        values = np.array([on_checkpoints(r["curve"], checkpoints, key) for r in runs], float)
        out.update(quartile_fields(values.reshape(len(runs), len(checkpoints)), prefix))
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


def parse_checkpoints(text: str) -> list[int]:
    """'20,30,50' -> [20, 30, 50], sorted and distinct; ValueError on a bad entry."""
    values = sorted({int(v) for v in text.split(",") if v.strip()})
    if not values or values[0] < 2:
        raise ValueError(f"--checkpoints: need positive call counts >= 2, got {text!r}")
    return values


def make_tasks(reps: int, budget: int, checkpoints: list[int]) -> list[Task]:
    """Every (strategy, seed) task, the slowest kinds first so the pool ends evenly."""
    sizes = tuple(c for c in checkpoints if c <= budget)
    order = ("none", *(s for s in CURVE_STRATEGIES if s != "none"), STAGNATION)
    return [Task(s, seed, budget, sizes) for s in order for seed in range(reps)]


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
            progress(
                f"[{k}/{len(tasks)}] {task.strategy:13s} seed {task.seed:2d}: "
                f"{last['calls']:3d} calls, h {last['alt_pct']:.2e} % M {last['mach_pct']:.2e} % "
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
    }


def build_document(
    results: list[dict], checkpoints: list[int], reference: TrajectoryArrays, args: Any
) -> dict[str, Any]:
    """The robustness.json object."""

    def of(strategy: str) -> list[dict]:
        return [r for r in results if r["strategy"] == strategy]

    return {
        "strategies": {s: strategy_summary(of(s), checkpoints) for s in CURVE_STRATEGIES if of(s)},
        **reference_counts(reference),
        "stagnation": stagnation_summary(of(STAGNATION)) if of(STAGNATION) else None,
        "settings": {"reps": args.reps, "budget": args.budget, "checkpoints": checkpoints},
        "machine": machine(),
        "runs": results,
    }


def write_csv(path: Path, results: list[dict]) -> None:
    """One row per curve point: strategy, seed, calls, alt_pct, mach_pct."""
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["strategy", "seed", "calls", "alt_pct", "mach_pct"])
        for r in results:
            for p in r["curve"]:
                writer.writerow([r["strategy"], r["seed"], p["calls"], p["alt_pct"], p["mach_pct"]])


def write_plot(json_path: Path, png_path: Path) -> None:
    """The Fig. 13 analogue, drawn by the report package from the written JSON."""
    from altraj.orchestrator.plots import save_figure
    from altraj.orchestrator.report.data import load_robustness
    from altraj.orchestrator.report.figures import robustness_figure

    save_figure(robustness_figure(load_robustness(json_path)), png_path)


def _cell(median: float | None, q25: float | None, q75: float | None) -> str:
    if median is None or q25 is None or q75 is None:
        return "-"
    return f"{median:.3g} [{q25:.3g}, {q75:.3g}]"


def results_table(doc: dict[str, Any]) -> str:
    """Median [25 %, 75 %] of both errors at TABLE_CALLS per strategy (Markdown)."""
    checkpoints = doc["settings"]["checkpoints"]
    columns = [c for c in TABLE_CALLS if c in checkpoints] or checkpoints
    rows = []
    for strategy, s in doc["strategies"].items():
        for var, name in (("alt", "altitude"), ("mach", "Mach")):
            cells = []
            for c in columns:
                k = s["calls"].index(c)
                cells.append(_cell(*(s[f"{var}_{q}"][k] for q in ("median", "q25", "q75"))))
            rows.append([f"{strategy} {name} [%]", *cells])
    return format_table(["strategy, error", *(f"{c} calls" for c in columns)], rows)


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
    from altraj.orchestrator.reference import cached_reference

    checkpoints = parse_checkpoints(args.checkpoints)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = config_from_args(args)
    reference = cached_reference(config, out)
    counts = reference_counts(reference)
    tasks = make_tasks(args.reps, args.budget, checkpoints)
    progress(
        f"reference: {counts['reference_rhs_evaluations']} RHS evaluations, "
        f"{counts['reference_exact_calls']} exact calls; {len(tasks)} tasks on "
        f"{args.workers} worker(s)"
    )
    results = run_pool(tasks, config.model_dump_json(), reference, args.workers)
    doc = build_document(results, checkpoints, reference, args)
    json_path = out / "robustness.json"
    json_path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    write_csv(out / "robustness.csv", results)
    written = [json_path, out / "robustness.csv"]
    if args.plot:
        write_plot(json_path, out / "robustness.png")
        written.append(out / "robustness.png")
    print(machine_line(doc["machine"]))
    print(
        f"reference: {counts['reference_rhs_evaluations']} RHS evaluations, "
        f"{counts['reference_exact_calls']} exact calls, {counts['reference_steps']} steps\n"
    )
    print(results_table(doc) + "\n")
    print(stagnation_table(doc["stagnation"]) + "\n")
    print("\n".join(str(p) for p in written))
    return 0
