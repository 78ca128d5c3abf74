"""``altraj bench calibration``: is the trajectory band calibrated, and where does it stop?

For each scenario and seed a ``gp`` study runs to its budget in-process, flying
``--samples`` posterior-sample trajectories at every iteration (docs/band.md). At each
iteration the exact reference trajectory, resampled on the study's common grid
``linspace(0, t_final, 201)``, is compared with the band: the fraction of grid times
where it lies inside [lo, hi], per state (h, Mach), against the nominal content of the
band (upper - lower quantile, 90 %). The stops are replayed on the same iteration
sequence (a stop rule only truncates it): the paper's stagnation rule, the band rule
(relative width < ``stop.band_tolerance``) and both; for each, the exact calls and the
mean relative error [%] of the mean trajectory against the reference (Fig. 13), and
whether the largest pointwise error is below the band tolerance (the "certificate").
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from altraj.bench.timing import machine
from altraj.common.domain import IDX_H, IDX_MACH
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.core.metrics import resample_held
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.reference import compute_reference, exact_model
from altraj.orchestrator.scenarios import load_scenario, scenario_names
from altraj.orchestrator.store import TrajectoryArrays
from altraj.orchestrator.study import Study

SCENARIOS: dict[str, dict[str, Any]] = {
    "default": {},
    # A second ascent: higher, faster start, another pitch and fuel schedule, 80 s,
    # with a prior corridor drawn for it.
    "short": {
        "initial": {"altitude_m": 24_000.0, "mach": 5.5, "gamma_deg": 1.0},
        "control": {
            "pitch_times_s": [0.0, 20.0, 50.0, 80.0],
            "pitch_deg": [4.5, 6.0, 5.0, 5.0],
            "far_times_s": [0.0, 25.0, 55.0, 80.0],
            "far": [0.022, 0.03, 0.016, 0.02],
        },
        "integrator": {"t_final_s": 80.0},
        "prior": {
            "times_s": [0.0, 80.0],
            "altitude_m": [24_000.0, 30_000.0],
            "mach": [5.5, 7.5],
        },
    },
}
VARIABLES = ("h", "mach")


@dataclass
class IterationRow:
    """One iteration of one study: calls, stagnation change, band width, coverage of the
    reference per state [-], mean errors [%] and the max pointwise relative error [-]."""

    n_calls: int
    change: float
    band_width: float
    coverage: list[float]
    error_pct: list[float]
    max_error: float


@dataclass
class StudyRows:
    scenario: str
    seed: int
    wall_s: float = 0.0
    rows: list[IterationRow] = field(default_factory=list)


def scenario_config(name: str, seed: int, samples: int, budget: int) -> StudyConfig:
    """A scenario of this benchmark, or a shipped one (``altraj scenarios``), with the
    seed, band samples and budget rule of this benchmark."""
    if name in SCENARIOS:
        data = json.loads(json.dumps(SCENARIOS[name]))
    else:
        data = load_scenario(name).model_dump(mode="json")
    data.setdefault("infill", {})["seed"] = seed
    data["stop"] = {"rule": "budget", "budget": budget, "band_samples": samples}
    return parse_config(data, f"scenario {name}")


def run_study(
    name: str, seed: int, samples: int, budget: int, reference: TrajectoryArrays
) -> StudyRows:
    """One study to its budget; the band of every iteration scored against the reference."""
    cfg = scenario_config(name, seed, samples, budget)
    result = StudyRows(name, seed)
    holder: dict[str, Study] = {}
    ref_grid: list[np.ndarray] = []

    def on_progress(event: dict[str, Any]) -> None:
        if event["event"] != "iteration":
            return
        study = holder["study"]
        band, it = study.band, study.record.iterations[-1]
        if not ref_grid:
            cols = [IDX_H, IDX_MACH]
            ref_grid.append(resample_held(study.grid, reference.t, reference.z[:, cols]))
        ref = ref_grid[0]
        assert band is not None
        mean = resample_held(study.grid, it.trajectory.t, it.trajectory.z[:, [IDX_H, IDX_MACH]])
        attrs = it.trajectory.attrs
        result.rows.append(
            IterationRow(
                n_calls=it.n_calls,
                change=float(it.change),
                band_width=band.relative_width,
                coverage=band.contains(ref).mean(axis=0).tolist(),
                error_pct=[float(attrs["alt_mean_pct"]), float(attrs["mach_mean_pct"])],
                max_error=float(np.max(np.abs(mean - ref) / np.abs(ref))),
            )
        )

    start = time.perf_counter()
    study = Study(
        cfg,
        LocalEvaluator(exact_model(cfg).evaluate_point),
        reference=reference,
        on_progress=on_progress,
    )
    holder["study"] = study
    study.run()
    result.wall_s = time.perf_counter() - start
    return result


def first_stop(rows: list[IterationRow], rule: str, cfg: StudyConfig) -> int | None:
    """Index of the iteration at which ``rule`` would have stopped, None if never."""
    stop, below = cfg.stop, 0
    for k, row in enumerate(rows):
        below = below + 1 if row.change < stop.tolerance else 0
        stagnated = below >= stop.patience
        narrow = row.band_width < stop.band_tolerance
        if {"stagnation": stagnated, "band": narrow, "band+stagnation": narrow and stagnated}[rule]:
            return k
    return None


def summarise(studies: list[StudyRows], samples: int, budget: int) -> dict[str, Any]:
    """Coverage and the stops, per scenario (JSON-able)."""
    out: dict[str, Any] = {}
    for name in dict.fromkeys(s.scenario for s in studies):
        group = [s for s in studies if s.scenario == name]
        cfg = scenario_config(name, 0, samples, budget)
        coverage = np.array([r.coverage for s in group for r in s.rows])
        late = np.array([r.coverage for s in group for r in s.rows[len(s.rows) // 2 :]])
        stops: dict[str, list[dict[str, Any]]] = {}
        for rule in ("stagnation", "band", "band+stagnation"):
            stops[rule] = []
            for s in group:
                k = first_stop(s.rows, rule, cfg)
                row = None if k is None else s.rows[k]
                stops[rule].append(
                    {"seed": s.seed, "iteration": k}
                    | (
                        {}
                        if row is None
                        else {
                            "calls": row.n_calls,
                            "alt_pct": row.error_pct[0],
                            "mach_pct": row.error_pct[1],
                            "max_error": row.max_error,
                            "band_width": row.band_width,
                            "coverage": row.coverage,
                        }
                    )
                )
        out[name] = {
            "nominal": cfg.stop.band_quantiles[1] - cfg.stop.band_quantiles[0],
            "band_tolerance": cfg.stop.band_tolerance,
            "iterations": len(coverage),
            "coverage_all": coverage.mean(axis=0).tolist(),
            "coverage_second_half": late.mean(axis=0).tolist(),
            "stops": stops,
            "wall_s": sum(s.wall_s for s in group),
            "studies": [
                {"seed": s.seed, "wall_s": s.wall_s, "rows": [r.__dict__ for r in s.rows]}
                for s in group
            ],
        }
    return out


def _median(values: list[float]) -> str:
    return f"{np.median(values):.4g}" if values else "-"


def markdown(summary: dict[str, Any]) -> str:
    """The coverage and stop tables."""
    lines = [
        "| scenario | iterations | nominal | coverage h (all / 2nd half) "
        "| coverage Mach (all / 2nd half) |",
        "|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        (ch, cm), (lh, lm) = s["coverage_all"], s["coverage_second_half"]
        lines.append(
            f"| {name} | {s['iterations']} | {s['nominal']:.0%} | {ch:.1%} / {lh:.1%} "
            f"| {cm:.1%} / {lm:.1%} |"
        )
    lines += [
        "",
        "| scenario | stop rule | reached | calls (median, per seed) | alt err % (median) "
        "| Mach err % (median) | max pointwise err < tol |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        for rule, stops in s["stops"].items():
            hit = [x for x in stops if x["iteration"] is not None]
            calls = ", ".join(str(x.get("calls", "-")) for x in stops)
            certified = sum(x["max_error"] < s["band_tolerance"] for x in hit)
            lines.append(
                f"| {name} | {rule} | {len(hit)}/{len(stops)} "
                f"| {_median([x['calls'] for x in hit])} ({calls}) "
                f"| {_median([x['alt_pct'] for x in hit])} "
                f"| {_median([x['mach_pct'] for x in hit])} | {certified}/{len(hit)} |"
            )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, default=5, help="initial DoEs per scenario")
    parser.add_argument("--first-seed", type=int, default=0, help="seeds first..first+seeds-1")
    parser.add_argument(
        "--scenarios",
        default="default,short",
        help=f"comma-separated, of {sorted(SCENARIOS)} or the shipped ones (altraj scenarios)",
    )
    parser.add_argument("--samples", type=int, default=16, help="sample trajectories M")
    parser.add_argument("--budget", type=int, default=100, help="exact calls per study")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    parser.add_argument(
        "--merge",
        type=Path,
        nargs="+",
        default=None,
        help="no run: summarise JSON files of earlier runs (e.g. one per seed, in parallel)",
    )


def load_studies(paths: list[Path]) -> list[StudyRows]:
    """The per-study rows of JSON files written with ``--out``."""
    studies = []
    for path in paths:
        for name, scenario in json.loads(path.read_text())["scenarios"].items():
            for s in scenario["studies"]:
                rows = [IterationRow(**r) for r in s["rows"]]
                studies.append(StudyRows(name, s["seed"], s.get("wall_s", 0.0), rows))
    return studies


def run(args: argparse.Namespace) -> int:
    names = [n.strip() for n in args.scenarios.split(",") if n.strip()]
    unknown = [n for n in names if n not in SCENARIOS and n not in scenario_names()]
    if unknown:
        raise SystemExit(f"unknown scenario(s) {unknown}; known: {sorted(SCENARIOS)}")
    studies = [] if args.merge is None else load_studies(args.merge)
    for name in names if args.merge is None else []:
        reference = compute_reference(scenario_config(name, 0, args.samples, args.budget))
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            rows = run_study(name, seed, args.samples, args.budget, reference.trajectory)
            print(f"{name} seed {seed}: {len(rows.rows)} iterations, {rows.wall_s:.0f} s")
            studies.append(rows)
    summary = summarise(studies, args.samples, args.budget)
    print(markdown(summary))
    if args.out is not None:
        payload = {"machine": machine(), "args": {k: str(v) for k, v in vars(args).items()}}
        payload["scenarios"] = summary
        args.out.write_text(json.dumps(payload, indent=1, default=float))
    return 0
