"""``altraj bench calibration``: is the trajectory error estimate calibrated, and is the
error stop reliable?

For each seed a ``gp`` study of the scenario runs to ``--budget`` in-process with the
linearised error estimate at every iteration (docs/band.md). At each iteration the
exact reference (its dense output) is compared with the estimate at the estimate's
nodes: the fraction of nodes where |truth - mean| <= z sd (z the two-sided normal
quantile of ``--level``, 90 %), per variable (h, Mach). With ``--samples M`` the
sample-trajectory band of the same iteration is scored too (on the study grid).

Phases (issue 12): iterations 5 onward, split at the iteration where the paper's
stagnation rule (replayed on the same sequence) would have stopped: "before" and
"after" the stagnation point; "overall" is both. The stops are replayed on the same
iteration sequence: the error rule (estimated mean error of h and Mach below
``--tolerance`` % at ``--confidence``) and stagnation; for each the calls and the true
mean errors [%] there, and for the error rule the fraction of studies whose true
error is below the tolerance (its reliability). Cost: the wall times per iteration of
the estimate, of the sample band and of the hyperparameter-mixture draws both use,
each against the mean surrogate trajectory's. With ``--output-z2`` each GP output is
also scored at the estimate's nodes against the exact model (one exact call per node):
the mean squared z-score of each output's error under the covariance the estimate
propagates, which says which output's predictive is off, before any dynamics.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import norm

from altraj.bench.timing import machine
from altraj.common.domain import Y_NAMES
from altraj.common.errors import UserError
from altraj.orchestrator.commands.common_args import (
    add_config_argument,
    config_from_args,
    print_json,
)
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.core.calibration import mixture_covariance
from altraj.orchestrator.core.error_estimate import ErrorEstimate, estimate_error
from altraj.orchestrator.core.gp import blas_policy
from altraj.orchestrator.core.loo_calibration import PREDICTIVE_CALIBRATIONS
from altraj.orchestrator.core.metrics import flight_values
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.reference import compute_reference, dense_of, exact_model
from altraj.orchestrator.store import TrajectoryArrays
from altraj.orchestrator.study import Study

Array = NDArray[np.float64]

FIRST_PHASE_ITERATION = 5
BOOTSTRAP_RESAMPLES = 2000
"""Resamples of the studies for the coverage confidence intervals (:func:`coverage_ci`)."""
CI_LEVEL = 0.95
DIAGNOSTICS = ("z2", "b_share", "coverage_no_b", "coverage_bias", "coverage_gp_part")
STAGNATION_SWEEP = (1e-4, 3e-5, 1e-5, 3e-6, 1e-6)
"""Stagnation tolerances replayed on the same studies (:func:`stagnation_sweep`)."""
VARIABLES = ("alt", "mach")


@dataclass
class IterationRow:
    """One iteration: calls, stagnation change, estimated and true mean errors [%],
    coverage of the linearised band per variable [-] (and of the sample band), and the
    wall times [s] of the mean trajectory and of the estimate."""

    n_calls: int
    change: float | None  # None while the stagnation window fills (infinite change)
    estimated_pct: list[float]
    true_pct: list[float]
    coverage: list[float]
    band_coverage: list[float] | None
    trajectory_s: float
    error_s: float
    band_s: float | None
    mixture_s: float | None = None
    compared: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    """Per compared predictive calibration: its ``coverage`` and ``estimated_pct`` (and
    the :func:`diagnostics` of its estimate)."""
    diagnostics: dict[str, list[float]] = field(default_factory=dict)
    """:func:`diagnostics` of the configured estimate."""
    output_z2: list[float] | None = None
    """:func:`output_z_squared` of the configured estimate (``--output-z2``), per output."""


@dataclass
class StudyRows:
    seed: int
    wall_s: float = 0.0
    rows: list[IterationRow] = field(default_factory=list)


def study_config(base: StudyConfig, seed: int, args: argparse.Namespace) -> StudyConfig:
    data = base.model_dump(mode="json")
    data["infill"].update(strategy="gp", seed=seed, mode="sync")
    data["stop"].update(
        rule="budget",
        budget=args.budget,
        band_samples=args.samples,
        error_estimate=True,
        error_tolerance=args.tolerance,
        error_confidence=args.confidence,
    )
    return parse_config(data, "calibration study")


def compared_estimates(
    study: Study, estimate: ErrorEstimate, names: list[str]
) -> dict[str, ErrorEstimate]:
    """The iteration's estimate with its output covariance rescaled by each of the
    predictive calibrations ``names`` instead of the configured one (same sensitivities,
    mixture and integration-error term): a gp study with the budget rule does not
    depend on its estimate, so every calibration is scored on the same iterations."""
    if not names:
        return {}
    lin = estimate.linearisation
    with blas_policy():  # the thread policy of surrogate_error, whose estimate this redoes
        raw = mixture_covariance(study.bank, study.mixture, lin.z)
        return {
            name: estimate_error(
                lin,
                PREDICTIVE_CALIBRATIONS.get(name)(study.config.infill.initial_points).calibrate(
                    study.bank, study.mixture, lin.z, raw
                ),
                estimate.discretisation,
            )
            for name in names
        }


def known_bias_half_width(b: Array, s: Array, level: float, steps: int = 60) -> Array:
    """Half-width c of the interval [-c, c] holding ``level`` of N(b, s^2) per element
    (b the known integration error, s the GP part's sd): Phi((c - b) / s) -
    Phi((-c - b) / s) = level, increasing in c, by bisection on [0, |b| + 4 s]."""
    lo, hi = np.zeros_like(b), np.abs(b) + 4.0 * s
    safe = np.where(s > 0.0, s, 1.0)
    for _ in range(steps):
        c = 0.5 * (lo + hi)
        content = np.where(s > 0.0, norm.cdf((c - b) / safe) - norm.cdf((-c - b) / safe), 1.0)
        lo, hi = np.where(content < level, c, lo), np.where(content < level, hi, c)
    return np.where(s > 0.0, hi, np.abs(b))


def diagnostics(estimate: ErrorEstimate, true_values: Array, level: float) -> dict[str, list]:
    """Per variable (h, Mach) at one iteration, over the estimate's nodes: ``z2`` the mean
    squared z-score of the true error e (a calibrated Gaussian estimate gives ~1; the
    variance factor it is off by), ``b_share`` the mean share b^2 / sd^2 of the
    integration-error term in the variance, and the coverage of three ways to use b:
    ``coverage_no_b`` |e| <= z s (s^2 = sd^2 - b^2, the GP part alone), ``coverage_bias``
    |e| <= c with c the ``level`` half-width of N(b, s^2) (b as the known bias it is,
    :func:`known_bias_half_width`), ``coverage_gp_part`` |e - b| <= z s (the GP part
    of the error against its own sd)."""
    z = float(norm.ppf(0.5 + level / 2))
    e, sd = true_values - estimate.values, estimate.sd
    b = np.zeros_like(e) if estimate.discretisation is None else estimate.discretisation
    s = np.sqrt(np.maximum(sd**2 - b**2, 0.0))
    tiny = np.finfo(float).tiny
    out = {
        "z2": np.mean(e**2 / np.maximum(sd**2, tiny), axis=0),
        "b_share": np.mean(b**2 / np.maximum(sd**2, tiny), axis=0),
        "coverage_no_b": np.mean(np.abs(e) <= z * s, axis=0),
        "coverage_bias": np.mean(np.abs(e) <= known_bias_half_width(b, s, level), axis=0),
        "coverage_gp_part": np.mean(np.abs(e - b) <= z * s, axis=0),
    }
    return {k: v.tolist() for k, v in out.items()}


def output_z_squared(errors: Array, output_covariance: Array) -> Array:
    """(4,) mean over the nodes of e_j^2 / C_j[i, i] per GP output j: ``errors`` (N, 4) the
    exact outputs minus the GP means at the estimate's nodes, ``output_covariance``
    (4, N, N) the covariance the estimate propagates (:class:`ErrorEstimate`). ~1 for a
    calibrated output; nodes where an output's variance is 0 are left out of its mean."""
    variance = np.diagonal(output_covariance, axis1=1, axis2=2).T  # (N, 4)
    known = variance > 0.0
    z2 = np.where(known, errors**2 / np.where(known, variance, 1.0), 0.0)
    return z2.sum(axis=0) / np.maximum(known.sum(axis=0), 1)


def run_study(
    config: StudyConfig,
    seed: int,
    reference: TrajectoryArrays,
    level: float,
    compare: list[str] | None = None,
    score_outputs: bool = False,
) -> StudyRows:
    """One study to its budget, each iteration's estimate scored against the reference
    (and the estimates of the ``compare`` calibrations, :func:`compared_estimates`; with
    ``score_outputs`` each GP output at the nodes against the exact model,
    :func:`output_z_squared`)."""
    truth = dense_of(reference)
    z = float(norm.ppf(0.5 + level / 2))
    confidence = config.stop.error_confidence
    result = StudyRows(seed)
    holder: dict[str, Study] = {}

    def on_progress(event: dict[str, Any]) -> None:
        if event["event"] != "iteration":
            return
        study = holder["study"]
        it, estimate = study.record.iterations[-1], study.error
        attrs = it.trajectory.attrs
        if estimate is None:
            return
        true_values = flight_values(truth(estimate.t))
        inside = np.abs(true_values - estimate.values) <= z * estimate.sd
        compared = {
            name: {
                "coverage": (np.abs(true_values - e.values) <= z * e.sd).mean(axis=0).tolist(),
                "estimated_pct": e.mean_error_pct(confidence).tolist(),
            }
            | diagnostics(e, true_values, level)
            for name, e in compared_estimates(study, estimate, compare or []).items()
        }
        out_z2 = None
        if score_outputs:
            nodes = estimate.linearisation.z
            errors = model.evaluate(nodes) - study.bank.predict_mean(nodes)
            out_z2 = output_z_squared(errors, estimate.output_covariance).tolist()
        band_cov = None
        if study.band is not None:
            band_cov = study.band.contains(flight_values(truth(study.grid))).mean(axis=0)
            band_cov = band_cov.tolist()
        result.rows.append(
            IterationRow(
                n_calls=it.n_calls,
                change=None if np.isinf(it.change) else float(it.change),
                estimated_pct=[float(attrs["error_alt_pct"]), float(attrs["error_mach_pct"])],
                true_pct=[float(attrs["alt_mean_pct"]), float(attrs["mach_mean_pct"])],
                coverage=inside.mean(axis=0).tolist(),
                band_coverage=band_cov,
                trajectory_s=float(it.trajectory_s),
                error_s=float(attrs["error_s"]),
                band_s=attrs.get("band_s"),
                mixture_s=attrs.get("mixture_s"),
                compared=compared,
                diagnostics=diagnostics(estimate, true_values, level),
                output_z2=out_z2,
            )
        )

    start = time.perf_counter()
    model = exact_model(config)
    study = Study(
        config, LocalEvaluator(model.evaluate_point), reference=reference, on_progress=on_progress
    )
    holder["study"] = study
    study.run()
    result.wall_s = time.perf_counter() - start
    return result


def stagnation_index(rows: list[IterationRow], tolerance: float, patience: int) -> int | None:
    """Iteration at which the paper's stagnation rule (change below ``tolerance`` for
    ``patience`` iterations in a row) would have stopped (None: never)."""
    below = 0
    for k, row in enumerate(rows):
        quiet = row.change is not None and row.change < tolerance
        below = below + 1 if quiet else 0
        if below >= patience:
            return k
    return None


def stagnation_sweep(
    studies: list[StudyRows], tolerances: list[float], error_tolerance: float, patience: int
) -> list[dict[str, Any]]:
    """The stagnation stop replayed at each of ``tolerances``: how many studies it
    stops, the median calls there and the fraction whose true error (max of h, Mach)
    is below ``error_tolerance`` [%]. The fair baseline for the error stop: the
    stagnation tolerance a user would have to pick to be as reliable, and its calls."""
    out = []
    for tolerance in tolerances:
        stops = [
            s.rows[k]
            for s in studies
            if (k := stagnation_index(s.rows, tolerance, patience)) is not None
        ]
        below = [max(r.true_pct) < error_tolerance for r in stops]
        out.append(
            {
                "tolerance": tolerance,
                "reached": len(stops),
                "studies": len(studies),
                "median_calls": float(np.median([r.n_calls for r in stops])) if stops else None,
                "reliability": float(np.mean(below)) if stops else None,
            }
        )
    return out


def error_stop_index(rows: list[IterationRow], tolerance: float) -> int | None:
    """First iteration whose estimated mean errors are both below ``tolerance`` [%]."""
    for k, row in enumerate(rows):
        if max(row.estimated_pct) < tolerance:
            return k
    return None


def _coverage(rows: list[IterationRow], attr: str = "coverage") -> dict[str, Any]:
    values = [v for r in rows if (v := _row_values(r, attr)) is not None]
    if not values:
        return {"alt": None, "mach": None, "iterations": 0}
    mean = np.mean(values, axis=0)
    return {"alt": float(mean[0]), "mach": float(mean[1]), "iterations": len(values)}


def _row_values(row: IterationRow, key: str) -> list[float] | None:
    """The row's (h, Mach) ``key``: an attribute (coverage, band_coverage) or one of
    its :data:`DIAGNOSTICS`."""
    if key in DIAGNOSTICS:
        return row.diagnostics.get(key)
    return getattr(row, key)


def phases_by_study(
    studies: list[StudyRows], config: StudyConfig
) -> dict[str, list[list[IterationRow]]]:
    """Each study's rows from iteration :data:`FIRST_PHASE_ITERATION` on, split at its
    replayed stagnation stop: "before_stagnation", "after_stagnation" and "overall"
    (both), one list of rows per study."""
    out: dict[str, list[list[IterationRow]]] = {
        "before_stagnation": [],
        "after_stagnation": [],
        "overall": [],
    }
    for s in studies:
        k_stag = stagnation_index(s.rows, config.stop.tolerance, config.stop.patience)
        tail = list(enumerate(s.rows[FIRST_PHASE_ITERATION:], FIRST_PHASE_ITERATION))
        after = [r for k, r in tail if k_stag is not None and k >= k_stag]
        before = [r for k, r in tail if k_stag is None or k < k_stag]
        out["before_stagnation"].append(before)
        out["after_stagnation"].append(after)
        out["overall"].append(before + after)
    return out


def coverage_ci(
    groups: list[list[IterationRow]], key: str = "coverage", seed: int = 0
) -> dict[str, list[float] | None]:
    """Percentile :data:`CI_LEVEL` interval of a phase cell's pooled mean of ``key`` per
    variable by the cluster bootstrap over studies (Davison & Hinkley 1997, Sec. 3.8):
    the studies are resampled with replacement, :data:`BOOTSTRAP_RESAMPLES` times, and
    their rows pooled, so the within-study correlation of the iterations (and of the
    nodes of one trajectory) is kept; the seeds are the independent unit."""
    sums, counts = [], []
    for rows in groups:
        values = [v for r in rows if (v := _row_values(r, key)) is not None]
        sums.append(np.sum(values, axis=0) if values else np.zeros(len(VARIABLES)))
        counts.append(len(values))
    if sum(counts) == 0:
        return {v: None for v in VARIABLES}
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(groups), size=(BOOTSTRAP_RESAMPLES, len(groups)))
    total = np.asarray(counts, dtype=float)[picks].sum(axis=1)
    pooled = np.asarray(sums)[picks].sum(axis=1) / np.maximum(total, 1.0)[:, None]
    pooled = pooled[total > 0]
    tails = [(1.0 - CI_LEVEL) / 2, (1.0 + CI_LEVEL) / 2]
    bounds = np.quantile(pooled, tails, axis=0)  # (2, variables)
    return {v: bounds[:, q].tolist() for q, v in enumerate(VARIABLES)}


def phase_diagnostics(phases: dict[str, list[list[IterationRow]]]) -> dict[str, Any]:
    """Per phase, the pooled mean of each of :data:`DIAGNOSTICS` (h, Mach) and the median
    over iterations of ``z2`` (heavy-tailed: a few iterations with errors of many sd)."""
    out: dict[str, Any] = {}
    for phase, groups in phases.items():
        rows = [r for g in groups for r in g]
        cell = {key: _coverage(rows, key) for key in DIAGNOSTICS}
        z2 = [r.diagnostics["z2"] for r in rows if "z2" in r.diagnostics]
        cell["z2_median"] = np.median(z2, axis=0).tolist() if z2 else None
        out[phase] = cell
    return out


def phase_output_z2(phases: dict[str, list[list[IterationRow]]]) -> dict[str, Any] | None:
    """Per phase and GP output, the mean and the median over iterations of the rows'
    ``output_z2`` (None: not scored)."""
    if not any(r.output_z2 is not None for g in phases["overall"] for r in g):
        return None
    out: dict[str, Any] = {}
    for phase, groups in phases.items():
        values = [r.output_z2 for g in groups for r in g if r.output_z2 is not None]
        mean = np.mean(values, axis=0) if values else [None] * len(Y_NAMES)
        median = np.median(values, axis=0) if values else [None] * len(Y_NAMES)
        out[phase] = {
            name: {"mean": _float(m), "median": _float(q)}
            for name, m, q in zip(Y_NAMES, mean, median, strict=True)
        } | {"iterations": len(values)}
    return out


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def summarise(studies: list[StudyRows], config: StudyConfig, level: float) -> dict[str, Any]:
    """Coverage overall and per phase with bootstrap intervals, the replayed stops and
    the cost (JSON-able)."""
    by_study = phases_by_study(studies, config)
    phases = {
        p: [r for g in by_study[p] for r in g] for p in ("before_stagnation", "after_stagnation")
    }
    error_stops, stagnation_stops = [], []
    tol = config.stop.error_tolerance
    for s in studies:
        k_stag = stagnation_index(s.rows, config.stop.tolerance, config.stop.patience)
        replays = ((error_stop_index(s.rows, tol), error_stops), (k_stag, stagnation_stops))
        for index, out in replays:
            row = None if index is None else s.rows[index]
            out.append(
                {"seed": s.seed, "iteration": index}
                | ({} if row is None else {"calls": row.n_calls, "true_pct": row.true_pct})
            )
    overall = phases["before_stagnation"] + phases["after_stagnation"]
    reached = [x for x in error_stops if x["iteration"] is not None]
    rows = [r for s in studies for r in s.rows]
    ratio = [r.error_s / r.trajectory_s for r in rows if r.trajectory_s > 0]
    band_ratio = [r.band_s / r.trajectory_s for r in rows if r.band_s and r.trajectory_s > 0]
    mixture_ratio = [
        r.mixture_s / r.trajectory_s for r in rows if r.mixture_s and r.trajectory_s > 0
    ]
    with_draws = [  # issue 12's target: the estimate and the draws it needs, per iteration
        (r.error_s + r.mixture_s) / r.trajectory_s
        for r in rows
        if r.mixture_s and r.trajectory_s > 0
    ]
    return {
        "nominal": level,
        "coverage": _coverage(overall) | {p: _coverage(v) for p, v in phases.items()},
        "coverage_ci": {p: coverage_ci(g) for p, g in by_study.items()},
        "diagnostics": phase_diagnostics(by_study),
        "output_z2": phase_output_z2(by_study),
        "coverage_all_iterations": _coverage(rows),
        "sample_band_coverage": _coverage(overall, "band_coverage")
        | {p: _coverage(v, "band_coverage") for p, v in phases.items()},
        "error_stop": {
            "tolerance_pct": tol,
            "confidence": config.stop.error_confidence,
            "reached": len(reached),
            "studies": len(error_stops),
            "reliability": (
                float(np.mean([max(x["true_pct"]) < tol for x in reached])) if reached else None
            ),
            "stops": error_stops,
        },
        "stagnation_stop": {"stops": stagnation_stops},
        "stagnation_sweep": stagnation_sweep(
            studies, list(STAGNATION_SWEEP), tol, config.stop.patience
        ),
        "cost": {
            "estimate_over_trajectory_median": float(np.median(ratio)) if ratio else None,
            "band_over_trajectory_median": float(np.median(band_ratio)) if band_ratio else None,
            "mixture_over_trajectory_median": (
                float(np.median(mixture_ratio)) if mixture_ratio else None
            ),
            "estimate_and_mixture_over_trajectory_median": (
                float(np.median(with_draws)) if with_draws else None
            ),
            "trajectory_s_median": float(np.median([r.trajectory_s for r in rows])),
            "error_s_median": float(np.median([r.error_s for r in rows])),
        },
    }


def compared_summaries(
    studies: list[StudyRows], config: StudyConfig, level: float, names: list[str]
) -> dict[str, Any]:
    """Coverage and error stop of each compared calibration on the same studies (the
    rows with that calibration's coverage and estimated errors; cost and sample band
    are the configured estimate's)."""
    out = {}
    for name in names:
        swapped = [
            StudyRows(
                s.seed,
                s.wall_s,
                [
                    replace(
                        r,
                        coverage=r.compared[name]["coverage"],
                        estimated_pct=r.compared[name]["estimated_pct"],
                        diagnostics={k: r.compared[name][k] for k in DIAGNOSTICS},
                    )
                    for r in s.rows
                ],
            )
            for s in studies
        ]
        summary = summarise(swapped, config, level)
        out[name] = {
            key: summary[key] for key in ("coverage", "coverage_ci", "diagnostics", "error_stop")
        }
    return out


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1%}"


def _fmt_ci(bounds: list[float] | None) -> str:
    return "" if bounds is None else f"[{bounds[0]:.1%}, {bounds[1]:.1%}]"


def markdown(summary: dict[str, Any]) -> str:
    """Coverage per phase, the error stop against stagnation, and the cost."""
    cov = summary["coverage"]
    lines = [
        "| phase | iterations | nominal | coverage h | coverage Mach |",
        "|---|---|---|---|---|",
    ]
    ci = summary["coverage_ci"]
    for phase, c, label in (
        ("before_stagnation", cov["before_stagnation"], "before_stagnation"),
        ("after_stagnation", cov["after_stagnation"], "after_stagnation"),
        ("overall", cov, f"overall (it. >= {FIRST_PHASE_ITERATION})"),
    ):
        cells = [f"{_fmt(c[v])} {_fmt_ci(ci[phase][v])}" for v in VARIABLES]
        lines.append(
            f"| {label} | {c['iterations']} | {summary['nominal']:.0%} | {cells[0]} | {cells[1]} |"
        )
    stop = summary["error_stop"]
    lines += ["", "| stop | seed | calls | true error h / Mach [%] |", "|---|---|---|---|"]
    stagnation = summary["stagnation_stop"]["stops"]
    for name, stops in (("error", stop["stops"]), ("stagnation", stagnation)):
        for x in stops:
            err = "-" if "true_pct" not in x else " / ".join(f"{v:.2g}" for v in x["true_pct"])
            lines.append(f"| {name} | {x['seed']} | {x.get('calls', '-')} | {err} |")
    reliability = stop["reliability"]
    lines += [
        "",
        f"error stop at {stop['tolerance_pct']:g} % ({stop['confidence']:.0%} confidence): "
        f"reached in {stop['reached']}/{stop['studies']}, true error below the tolerance in "
        f"{_fmt(reliability)} of those; estimate cost "
        f"{summary['cost']['estimate_over_trajectory_median']:.2f}x the mean trajectory"
        + _ratio_note(summary["cost"]),
        "",
        "| stagnation tolerance | stops | median calls | true error below the tolerance |",
        "|---|---|---|---|",
    ]
    for x in summary["stagnation_sweep"]:
        calls = "-" if x["median_calls"] is None else f"{x['median_calls']:g}"
        lines.append(
            f"| {x['tolerance']:g} | {x['reached']}/{x['studies']} | {calls} "
            f"| {_fmt(x['reliability'])} |"
        )
    return "\n".join(lines)


def _ratio_note(cost: dict[str, Any]) -> str:
    """ ", mixture draws 0.9x, band 60x" for the ratios that were measured."""
    parts = [
        f", {name} {cost[key]:.2f}x"
        for name, key in (
            ("mixture draws", "mixture_over_trajectory_median"),
            ("estimate + draws", "estimate_and_mixture_over_trajectory_median"),
            ("band", "band_over_trajectory_median"),
        )
        if cost.get(key) is not None
    ]
    return "".join(parts)


def saved_studies(paths: list[Path]) -> tuple[list[StudyRows], list[str]]:
    """The studies of earlier runs' ``--out`` files (one scenario, distinct seeds) and the
    calibrations every row of them compared; UserError for a file that is not one."""
    studies: list[StudyRows] = []
    for path in paths:
        try:
            saved = json.loads(path.read_text())["studies"]
            studies += [
                StudyRows(
                    int(s["seed"]), float(s["wall_s"]), [IterationRow(**r) for r in s["rows"]]
                )
                for s in saved
            ]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UserError(f"--merge {path}: not a calibration bench --out file ({exc})") from exc
    seeds = [s.seed for s in studies]
    if len(set(seeds)) != len(seeds):
        raise UserError(f"--merge: a seed appears twice ({sorted(seeds)})")
    rows = [r for s in studies for r in s.rows]
    compare = [
        name for name in (rows[0].compared if rows else {}) if all(name in r.compared for r in rows)
    ]
    return sorted(studies, key=lambda s: s.seed), compare


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--seeds", type=int, default=5, help="initial DoEs (seeds 0..N-1)")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed")
    parser.add_argument("--budget", type=int, default=80, help="exact calls per study")
    parser.add_argument("--samples", type=int, default=0, help="also score M sample trajectories")
    parser.add_argument("--level", type=float, default=0.9, help="nominal content of the band")
    parser.add_argument("--tolerance", type=float, default=0.01, help="error stop tolerance [%%]")
    parser.add_argument("--confidence", type=float, default=0.9, help="error stop confidence")
    parser.add_argument(
        "--compare-calibrations",
        default="",
        help="also score these predictive calibrations on the same studies, comma-separated "
        "(surrogate.predictive_calibration names, e.g. none,loo-local)",
    )
    parser.add_argument(
        "--output-z2",
        action="store_true",
        help="also score each GP output against the exact model at the estimate's nodes "
        "(mean squared z-score per output; one exact-model call per node)",
    )
    parser.add_argument(
        "--merge",
        type=Path,
        nargs="+",
        default=None,
        help="summarise the studies saved by earlier runs' --out (one scenario, distinct "
        "seeds) instead of running any; the scenario or config gives the stop settings",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")


def run(args: argparse.Namespace) -> int:
    base = config_from_args(args)
    config = study_config(base, args.first_seed, args)
    compare = [name.strip() for name in args.compare_calibrations.split(",") if name.strip()]
    for name in compare:  # an unknown name fails before any study
        if name not in PREDICTIVE_CALIBRATIONS:
            known = ", ".join(PREDICTIVE_CALIBRATIONS.names())
            raise UserError(f"--compare-calibrations: unknown {name!r}; known: {known}")
    if args.merge:
        studies, compare = saved_studies(args.merge)
    else:
        studies = []
        reference = compute_reference(config).trajectory
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            rows = run_study(
                study_config(base, seed, args),
                seed,
                reference,
                args.level,
                compare,
                args.output_z2,
            )
            if not args.json:
                print(f"seed {seed}: {len(rows.rows)} iterations, {rows.wall_s:.0f} s", flush=True)
            studies.append(rows)
    summary = summarise(studies, config, args.level)
    if compare:
        summary["compared_calibrations"] = compared_summaries(studies, config, args.level, compare)
    payload = {
        "machine": machine(),
        "scenario": getattr(args, "scenario", None) or getattr(args, "config", None) or "default",
        "seeds": len(studies),
        **summary,
        "studies": [
            {"seed": s.seed, "wall_s": s.wall_s, "rows": [asdict(r) for r in s.rows]}
            for s in studies
        ],
    }
    if args.out is not None:
        args.out.write_text(json.dumps(payload, indent=1))
    if args.json:
        print_json(payload)
    else:
        print(markdown(summary))
    return 0
