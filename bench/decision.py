"""``altraj bench decision``: the orchestrator's time per infill decision vs DoE size.

One decision is what the loop does between two batches of exact calls:

1. refit the GP bank, warm-started as in the loop: the bank is first fitted cold on
   the first n - 4 points, then the timed warm refit follows on all n;
2. integrate the surrogate trajectory (``integrate_trajectory`` on the bank);
3. the four predictive variances at its accepted steps;
4. the selection (``select_gp``, deduplicated against the DoE).

The DoE is that of a realistic study: a gp study of the example ascent with
``stop.rule = "budget"`` to n calls. On the example it runs out of new points
("exhausted") after ~120 calls, because its surrogate trajectory has settled on
the reference's ~30 steps; beyond that the DoE is topped up with exact
evaluations at points near the reference trajectory (random times, a 2 %
Gaussian perturbation in the unit cube), which is where further infill lands.
"""

from __future__ import annotations

import argparse
import copy
import json
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from altraj.bench.timing import (
    format_table,
    machine,
    machine_line,
    median_s,
    progress,
    result_and_median_s,
    timed,
)
from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args
from altraj.orchestrator.config import StudyConfig, parse_config

if TYPE_CHECKING:
    from altraj.orchestrator.core.gp import GPBank

BATCH = 4
"""Points added between the cold fit and the timed warm refit (the loop's 1-4)."""
TOP_UP_SIGMA = 0.02
"""Standard deviation of the top-up points around the reference [unit-cube units]."""
TARGET_N, TARGET_S = 250, 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--sizes", default="50,100,250,500", help="comma-separated DoE sizes")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per part (median)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the study's initial DoE")
    parser.add_argument(
        "--profile",
        action="store_true",
        help=f"also print the top functions (cProfile) of one decision at n = {TARGET_N}",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


# --------------------------------------------------------------------------- the DoE


@dataclass(frozen=True)
class Doe:
    """Inputs z (n, 6) and outputs y (n, 4) in study order, and where they came from."""

    z: NDArray[np.float64]
    y: NDArray[np.float64]
    from_study: int
    study_stop: str


def _study_doe(config: StudyConfig, n: int, seed: int) -> tuple[NDArray, NDArray, str]:
    """The successful (z, y) of a gp study with the budget rule to n calls, and its stop."""
    from altraj.orchestrator.evaluator import LocalEvaluator
    from altraj.orchestrator.reference import exact_model
    from altraj.orchestrator.study import Study

    data = config.model_dump(mode="json")
    data["infill"].update(strategy="gp", seed=seed)
    data["stop"].update(rule="budget", budget=n)
    study = Study(
        parse_config(data, "decision study"), LocalEvaluator(exact_model(config).evaluate_point)
    )
    summary = study.run()
    z, y = study.record.ok_arrays()
    return np.asarray(z, float), np.asarray(y, float), summary.stop_reason


def _near_reference(config: StudyConfig, k: int, seed: int) -> tuple[NDArray, NDArray]:
    """k exact evaluations at random points near the reference trajectory."""
    from altraj.orchestrator.reference import compute_reference, exact_model

    ref = compute_reference(config).trajectory
    domain = config.domain.to_domain()
    rng = np.random.default_rng([seed, 1])
    times = rng.uniform(ref.t[0], ref.t[-1], k)
    z_ref = np.column_stack([np.interp(times, ref.t, col) for col in ref.z.T])
    u = domain.to_unit(z_ref) + rng.normal(0.0, TOP_UP_SIGMA, z_ref.shape)
    z = domain.from_unit(np.clip(u, 0.0, 1.0))
    model = exact_model(config)
    return z, np.array([model.evaluate_point(row) for row in z])


def realistic_doe(config: StudyConfig, n: int, seed: int = 0) -> Doe:
    """n DoE points: a gp study's, topped up near the reference if the study stops early."""
    z, y, stop = _study_doe(config, n, seed)
    z, y = z[:n], y[:n]
    from_study = z.shape[0]
    if from_study < n:
        z_extra, y_extra = _near_reference(config, n - from_study, seed)
        z, y = np.vstack([z, z_extra]), np.vstack([y, y_extra])
    return Doe(z, y, from_study, stop)


# --------------------------------------------------------------------------- one decision


@dataclass(frozen=True)
class DecisionTiming:
    """Median wall times [s] of the parts of one decision at n DoE points, and counts."""

    n: int
    from_study: int
    cold_fit_s: float
    refit_s: float
    trajectory_s: float
    variance_s: float
    selection_s: float
    total_s: float
    lml_evaluations: int
    steps: int
    rhs_evaluations: int
    trajectory_status: str

    @property
    def parts(self) -> dict[str, float]:
        return {
            "refit": self.refit_s,
            "trajectory": self.trajectory_s,
            "variance": self.variance_s,
            "selection": self.selection_s,
        }


def _cold_bank(config: StudyConfig, doe: Doe, seed: int) -> tuple[GPBank, float]:
    """A GP bank fitted cold on all but the last BATCH points, and that fit's time [s]."""
    from altraj.orchestrator.core.gp import GPBank

    bank = GPBank(config.domain.to_domain(), config.surrogate, seed=seed)
    _, wall = timed(lambda: bank.fit(doe.z[:-BATCH], doe.y[:-BATCH], warm_start=False))
    return bank, wall


def time_decision(config: StudyConfig, doe: Doe, repeats: int, seed: int = 0) -> DecisionTiming:
    """Time the four parts of one decision on ``doe`` (see the module docstring)."""
    cold, cold_s = _cold_bank(config, doe, seed)
    return time_parts(config, doe, cold, cold_s, repeats)


def time_parts(
    config: StudyConfig, doe: Doe, cold: GPBank, cold_s: float, repeats: int
) -> DecisionTiming:
    """Time refit (from the cold bank), trajectory, variance and selection on ``doe``."""
    from altraj.orchestrator.core.infill import DEDUP_TOL, select_gp
    from altraj.orchestrator.core.trajectory import integrate_trajectory

    banks = []

    def refit() -> None:
        bank = copy.deepcopy(cold)
        banks.append((bank, bank.fit(doe.z, doe.y, warm_start=True)))

    refit_s = median_s(refit, repeats)
    bank, summaries = banks[-1]
    traj, trajectory_s = result_and_median_s(lambda: integrate_trajectory(config, bank), repeats)
    variance, variance_s = result_and_median_s(lambda: bank.predict_variance(traj.z), repeats)
    domain = config.domain.to_domain()
    _, selection_s = result_and_median_s(
        lambda: select_gp(traj.z, variance, doe.z, domain, DEDUP_TOL), repeats
    )
    parts = (refit_s, trajectory_s, variance_s, selection_s)
    return DecisionTiming(
        n=doe.z.shape[0],
        from_study=doe.from_study,
        cold_fit_s=cold_s,
        refit_s=refit_s,
        trajectory_s=trajectory_s,
        variance_s=variance_s,
        selection_s=selection_s,
        total_s=sum(parts),
        lml_evaluations=sum(s.n_evaluations for s in summaries),
        steps=len(traj.t),
        rhs_evaluations=traj.rhs_evaluations,
        trajectory_status=traj.status,
    )


# --------------------------------------------------------------------------- output


def decision_table(timings: list[DecisionTiming]) -> str:
    """One row per DoE size: the parts [ms], the total and where the time goes."""
    rows = []
    for d in timings:
        share = max(d.parts, key=d.parts.__getitem__)
        rows.append(
            [
                d.n,
                d.from_study,
                f"{d.cold_fit_s * 1e3:.0f}",
                f"{d.refit_s * 1e3:.1f}",
                d.lml_evaluations,
                f"{d.trajectory_s * 1e3:.1f}",
                f"{d.rhs_evaluations}/{d.steps}",
                f"{d.trajectory_s / d.rhs_evaluations * 1e6:.0f}",
                f"{d.variance_s * 1e3:.2f}",
                f"{d.selection_s * 1e3:.2f}",
                f"{d.total_s * 1e3:.1f}",
                f"{share} {d.parts[share] / d.total_s:.0%}",
            ]
        )
    headers = [
        "n",
        "from study",
        "cold fit [ms]",
        "warm refit [ms]",
        "LML evals",
        "trajectory [ms]",
        "RHS/steps",
        "µs/RHS",
        "variance [ms]",
        "selection [ms]",
        "total [ms]",
        "largest part",
    ]
    return format_table(headers, rows)


def profile_decision(config: StudyConfig, doe: Doe, top: int = 15) -> str:
    """cProfile of one decision after the cold fit (each part run twice: once for its
    result, once timed): the ``top`` functions by own time."""
    import cProfile
    import io
    import pstats

    cold, cold_s = _cold_bank(config, doe, 0)
    profiler = cProfile.Profile()
    profiler.runcall(time_parts, config, doe, cold, cold_s, 1)
    out = io.StringIO()
    stats = pstats.Stats(profiler, stream=out)
    stats.strip_dirs().sort_stats("tottime").print_stats(top)
    return out.getvalue()


def parse_sizes(text: str) -> list[int]:
    """'50,100' -> [50, 100]; every size must exceed BATCH + 1."""
    sizes = [int(v) for v in text.split(",") if v.strip()]
    if not sizes or min(sizes) <= BATCH + 1:
        raise ValueError(f"--sizes: need sizes > {BATCH + 1}, got {text!r}")
    return sizes


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    sizes = parse_sizes(args.sizes)
    progress(f"building a realistic DoE of {max(sizes)} points (gp study + top-up)")
    doe = realistic_doe(config, max(sizes), args.seed)
    progress(f"  {doe.from_study} points from the study (stop: {doe.study_stop})")
    timings = []
    for n in sizes:
        sub = Doe(doe.z[:n], doe.y[:n], min(doe.from_study, n), doe.study_stop)
        timings.append(time_decision(config, sub, args.repeats, args.seed))
        progress(f"  n = {n}: total {timings[-1].total_s * 1e3:.1f} ms")
    info = machine()
    if args.json:
        doc = {
            "machine": info,
            "repeats": args.repeats,
            "batch": BATCH,
            "study_stop": doe.study_stop,
            "timings": [{**asdict(t), "parts_s": t.parts} for t in timings],
        }
        print(json.dumps(doc, allow_nan=False))
        return 0
    print(machine_line(info))
    print(f"median of {args.repeats} repeats; DoE: gp study (stop: {doe.study_stop}) + top-up\n")
    print(decision_table(timings))
    at_target = [t for t in timings if t.n == TARGET_N]
    if at_target:
        verdict = "met" if at_target[0].total_s <= TARGET_S else "MISSED"
        print(f"\ntarget <= {TARGET_S} s at n = {TARGET_N}: {verdict}")
    if args.profile:
        n = TARGET_N if TARGET_N in sizes else max(sizes)
        sub = Doe(doe.z[:n], doe.y[:n], min(doe.from_study, n), doe.study_stop)
        print(f"\nprofile of one decision at n = {n} (cold fit excluded):")
        print(profile_decision(config, sub))
    return 0
