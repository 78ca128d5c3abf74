"""``altraj bench decision``: the orchestrator's time per infill decision vs DoE size.

One decision is what the loop does between two batches of exact calls:

1. bring the GP bank up to date with the last 4 points, from a bank on the first
   n - 4 (fitted cold, or above ``--cold-max`` conditioned at a cold fit's
   hyperparameters), either by a full warm-started re-optimisation (the paper, the
   ``always`` update policy) or, between re-optimisations of the ``every_k`` and
   ``gradient`` policies, by growing the Cholesky factors (``GPBank.update``), for
   ``gradient`` with the kept inverses K^-1 (``GPBank.keep_inverses``: computed by the
   policy's last re-optimisation, grown here), plus one likelihood-gradient check
   (``GPBank.projected_gradient``; the ``every_k`` policy needs neither, so its
   decision is that much cheaper);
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
import statistics
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from numpy.typing import NDArray

from altraj.bench.timing import (
    format_table,
    machine,
    machine_line,
    progress,
    result_and_median_s,
    timed,
)
from altraj.common.errors import UserError
from altraj.orchestrator.commands.common_args import add_config_argument, config_from_args
from altraj.orchestrator.config import StudyConfig, parse_config

if TYPE_CHECKING:
    from altraj.orchestrator.core.gp import GPBank

T = TypeVar("T")

BATCH = 4
"""Points added between the cold fit and the timed warm refit (the loop's 1-4)."""
STUDY_MAX = 120
"""Most DoE points taken from the gp study; the rest are topped up near the reference.
A study of the example ascent used to run out of candidates at 119 calls; since the
loop's farthest-point fallback (issue 11) it goes on, and a study to n = 2000 calls
(a refit per iteration at every n) takes hours, far longer than the decision it feeds."""
TOP_UP_SIGMA = 0.02
"""Standard deviation of the top-up points around the reference [unit-cube units]."""
POLICY_TARGET_S = {500: 0.060, 2000: 0.400}
"""Issue 15: the decision between re-optimisations [s] at these n."""
REFIT_TARGET_N, REFIT_TARGET_S = 500, 0.200
"""Issue 15: one full (warm) re-optimisation [s] at this n."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--sizes", default="50,100,250,500", help="comma-separated DoE sizes")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per part (median)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the study's initial DoE")
    parser.add_argument(
        "--profile",
        action="store_true",
        help="also print the top functions (cProfile) of one decision at the size nearest 250",
    )
    parser.add_argument(
        "--cold-max",
        type=int,
        default=500,
        help="largest n fitted cold; above, the bank starts from a cold fit on this many",
    )
    parser.add_argument(
        "--refit-max", type=int, default=1000, help="largest n at which a warm refit is timed"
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
    """n DoE points: a gp study's (at most :data:`STUDY_MAX`), topped up near the
    reference beyond that or if the study stops early."""
    z, y, stop = _study_doe(config, min(n, STUDY_MAX), seed)
    z, y = z[:n], y[:n]
    from_study = z.shape[0]
    if from_study < n:
        z_extra, y_extra = _near_reference(config, n - from_study, seed)
        z, y = np.vstack([z, z_extra]), np.vstack([y, y_extra])
    return Doe(z, y, from_study, stop)


# --------------------------------------------------------------------------- one decision


@dataclass(frozen=True)
class DecisionTiming:
    """Median wall times [s] of the parts of one decision at n DoE points, and counts.

    Three decisions: refit every iteration (``refit`` + the rest: ``total_s``, the
    ``always`` policy), and between re-optimisations the incremental one (``update``
    of the factors by the last BATCH points + the rest: ``update_total_s``, the
    ``every_k`` policy) and for the ``gradient`` policy the update growing the kept
    inverses too (``tracked_update_s``) plus one check (``gradient_s``): its total is
    ``policy_total_s``. ``refit_s`` is a full (warm-started) re-optimisation, None
    above ``--refit-max`` points; ``cold_fit_s`` None above ``--cold-max`` (the bank
    then starts from the hyperparameters of a cold fit on the first --cold-max points).
    """

    n: int
    from_study: int
    cold_fit_s: float | None
    refit_s: float | None
    update_s: float
    tracked_update_s: float
    gradient_s: float
    trajectory_s: float
    variance_s: float
    selection_s: float
    total_s: float | None
    update_total_s: float
    policy_total_s: float
    lml_evaluations: int | None
    steps: int
    rhs_evaluations: int
    trajectory_status: str

    @property
    def parts(self) -> dict[str, float]:
        """The refit-every-iteration decision's parts (the policy's: :attr:`policy_parts`)."""
        return {
            "refit": self.refit_s if self.refit_s is not None else float("nan"),
            "trajectory": self.trajectory_s,
            "variance": self.variance_s,
            "selection": self.selection_s,
        }

    @property
    def policy_parts(self) -> dict[str, float]:
        return {
            "update": self.tracked_update_s,
            "gradient": self.gradient_s,
            "trajectory": self.trajectory_s,
            "variance": self.variance_s,
            "selection": self.selection_s,
        }


def _cold_bank(config: StudyConfig, z: NDArray, y: NDArray, seed: int) -> tuple[GPBank, float]:
    """A GP bank fitted cold on (z, y), and that fit's time [s]."""
    from altraj.orchestrator.core.gp import GPBank

    bank = GPBank(config.domain.to_domain(), config.surrogate, seed=seed)
    _, wall = timed(lambda: bank.fit(z, y, warm_start=False))
    return bank, wall


def _start_bank(
    config: StudyConfig, doe: Doe, seed: int, cold_max: int
) -> tuple[GPBank, float | None]:
    """The bank before the decision: on all but the last BATCH points, fitted cold when
    n <= cold_max (and that fit's time), else conditioned at the hyperparameters of a
    cold fit on the first cold_max - BATCH points (a cold fit at thousands of points
    takes minutes and is not part of a decision)."""
    z, y = doe.z[:-BATCH], doe.y[:-BATCH]
    if doe.z.shape[0] <= cold_max:
        return _cold_bank(config, z, y, seed)
    bank, _ = _cold_bank(config, z[: cold_max - BATCH], y[: cold_max - BATCH], seed)
    bank.condition(z, y)
    return bank, None


def time_decision(
    config: StudyConfig,
    doe: Doe,
    repeats: int,
    seed: int = 0,
    cold_max: int = 500,
    refit_max: int = 1000,
) -> DecisionTiming:
    """Time the parts of one decision on ``doe`` (see the module docstring)."""
    start, cold_s = _start_bank(config, doe, seed, cold_max)
    return time_parts(config, doe, start, cold_s, repeats, refit=doe.z.shape[0] <= refit_max)


def _on_copies(bank: GPBank, repeats: int, step: Callable[[GPBank], T]) -> tuple[GPBank, T, float]:
    """Run ``step`` on 1 + repeats copies of ``bank`` (copying untimed): the last copy,
    its result and the median time [s] of the timed runs."""
    copies = [copy.deepcopy(bank) for _ in range(1 + max(repeats, 1))]
    result = step(copies[0])  # warm-up
    times = []
    for c in copies[1:]:
        result, wall = timed(lambda c=c: step(c))
        times.append(wall)
    return copies[-1], result, statistics.median(times)


def time_parts(
    config: StudyConfig,
    doe: Doe,
    start: GPBank,
    cold_s: float | None,
    repeats: int,
    refit: bool = True,
) -> DecisionTiming:
    """Time refit and update (from ``start``), trajectory, variance and selection on ``doe``."""
    from altraj.orchestrator.core.infill import DEDUP_TOL, select_gp
    from altraj.orchestrator.core.trajectory import integrate_trajectory

    refit_s = evaluations = None
    if refit:
        _, summaries, refit_s = _on_copies(
            start, repeats, lambda b: b.fit(doe.z, doe.y, warm_start=True)
        )
        evaluations = sum(s.n_evaluations for s in summaries)
    bank, _, update_s = _on_copies(start, repeats, lambda b: b.update(doe.z, doe.y))
    tracking = copy.deepcopy(start)
    tracking.keep_inverses()  # as the gradient policy's last re-optimisation left it
    tracked, _, tracked_update_s = _on_copies(tracking, repeats, lambda b: b.update(doe.z, doe.y))
    _, gradient_s = result_and_median_s(tracked.projected_gradient, repeats)
    traj, trajectory_s = result_and_median_s(lambda: integrate_trajectory(config, bank), repeats)
    variance, variance_s = result_and_median_s(lambda: bank.predict_variance(traj.z), repeats)
    domain = config.domain.to_domain()
    _, selection_s = result_and_median_s(
        lambda: select_gp(traj.z, variance, doe.z, domain, DEDUP_TOL), repeats
    )
    rest = trajectory_s + variance_s + selection_s
    return DecisionTiming(
        n=doe.z.shape[0],
        from_study=doe.from_study,
        cold_fit_s=cold_s,
        refit_s=refit_s,
        update_s=update_s,
        tracked_update_s=tracked_update_s,
        gradient_s=gradient_s,
        trajectory_s=trajectory_s,
        variance_s=variance_s,
        selection_s=selection_s,
        total_s=None if refit_s is None else refit_s + rest,
        update_total_s=update_s + rest,
        policy_total_s=tracked_update_s + gradient_s + rest,
        lml_evaluations=evaluations,
        steps=len(traj.t),
        rhs_evaluations=traj.rhs_evaluations,
        trajectory_status=traj.status,
    )


# --------------------------------------------------------------------------- output


def _ms(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value * 1e3:.{digits}f}"


def decision_table(timings: list[DecisionTiming]) -> str:
    """One row per DoE size: the parts [ms] and both totals."""
    rows = [
        [
            d.n,
            d.from_study,
            _ms(d.cold_fit_s, 0),
            _ms(d.refit_s),
            "-" if d.lml_evaluations is None else d.lml_evaluations,
            _ms(d.update_s, 2),
            _ms(d.tracked_update_s, 2),
            _ms(d.gradient_s),
            _ms(d.trajectory_s),
            f"{d.rhs_evaluations}/{d.steps}",
            _ms(d.variance_s, 2),
            _ms(d.selection_s, 2),
            _ms(d.total_s),
            _ms(d.update_total_s),
            _ms(d.policy_total_s),
        ]
        for d in timings
    ]
    headers = [
        "n",
        "from study",
        "cold fit [ms]",
        "warm refit [ms]",
        "LML evals",
        "update [ms]",
        "update, K^-1 kept [ms]",
        "gradient [ms]",
        "trajectory [ms]",
        "RHS/steps",
        "variance [ms]",
        "selection [ms]",
        "total: refit [ms]",
        "update [ms]",
        "update+gradient [ms]",
    ]
    return format_table(headers, rows)


def target_lines(timings: list[DecisionTiming]) -> list[str]:
    """Verdicts on the targets of the sizes measured (issue 15)."""
    lines = []
    for d in timings:
        if d.n in POLICY_TARGET_S:
            limit = POLICY_TARGET_S[d.n]
            for what, total in (
                ("update", d.update_total_s),
                ("update+gradient", d.policy_total_s),
            ):
                verdict = "met" if total <= limit else "MISSED"
                lines.append(f"decision ({what}) <= {limit * 1e3:.0f} ms at n = {d.n}: {verdict}")
        if d.n == REFIT_TARGET_N and d.refit_s is not None:
            verdict = "met" if d.refit_s <= REFIT_TARGET_S else "MISSED"
            lines.append(
                f"full re-optimisation <= {REFIT_TARGET_S * 1e3:.0f} ms at n = {d.n}: {verdict}"
            )
    return lines


def profile_decision(config: StudyConfig, doe: Doe, top: int = 15) -> str:
    """cProfile of one decision after the cold fit (each part run twice: once for its
    result, once timed): the ``top`` functions by own time."""
    import cProfile
    import io
    import pstats

    start, cold_s = _start_bank(config, doe, 0, doe.z.shape[0])
    profiler = cProfile.Profile()
    profiler.runcall(time_parts, config, doe, start, cold_s, 1)
    out = io.StringIO()
    stats = pstats.Stats(profiler, stream=out)
    stats.strip_dirs().sort_stats("tottime").print_stats(top)
    return out.getvalue()


def parse_sizes(text: str) -> list[int]:
    """'50,100' -> [50, 100]; every size must exceed BATCH + 1."""
    try:
        sizes = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UserError(f"--sizes: comma-separated integers, got {text!r}") from None
    if not sizes or min(sizes) <= BATCH + 1:
        raise UserError(f"--sizes: need sizes > {BATCH + 1}, got {text!r}")
    return sizes


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    sizes = parse_sizes(args.sizes)
    if args.cold_max <= BATCH + 1:
        raise UserError(f"--cold-max must exceed {BATCH + 1}, got {args.cold_max}")
    progress(f"building a realistic DoE of {max(sizes)} points (gp study + top-up)")
    doe = realistic_doe(config, max(sizes), args.seed)
    progress(f"  {doe.from_study} points from the study (stop: {doe.study_stop})")
    timings = []
    for n in sizes:
        sub = Doe(doe.z[:n], doe.y[:n], min(doe.from_study, n), doe.study_stop)
        timings.append(
            time_decision(config, sub, args.repeats, args.seed, args.cold_max, args.refit_max)
        )
        d = timings[-1]
        progress(f"  n = {n}: refit total {_ms(d.total_s)} ms, policy {_ms(d.policy_total_s)} ms")
    info = machine()
    if args.json:
        doc = {
            "machine": info,
            "repeats": args.repeats,
            "batch": BATCH,
            "study_stop": doe.study_stop,
            "cold_max": args.cold_max,
            "refit_max": args.refit_max,
            "timings": [
                {**asdict(t), "parts_s": t.parts, "policy_parts_s": t.policy_parts} for t in timings
            ],
            "targets": target_lines(timings),
        }
        print(json.dumps(doc, allow_nan=True))
        return 0
    print(machine_line(info))
    print(f"median of {args.repeats} repeats; DoE: gp study (stop: {doe.study_stop}) + top-up\n")
    print(decision_table(timings))
    for line in target_lines(timings):
        print(line)
    if args.profile:
        n = min(sizes, key=lambda size: abs(size - 250))
        sub = Doe(doe.z[:n], doe.y[:n], min(doe.from_study, n), doe.study_stop)
        print(f"\nprofile of one decision at n = {n} (cold fit excluded):")
        print(profile_decision(config, sub))
    return 0
