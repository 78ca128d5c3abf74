"""The direct reference trajectory: RK45 with the exact model in the loop.

Computed in-process with the representative model, counted (every exact call,
trim iterations included), and cached in an HDF5 file keyed by a hash of the
scenario (vehicle, initial state, control law, integrator, domain, accuracy grid),
so that a series of studies computes it once.

Two direct runs (docs/benchmarks.md, "Accuracy"):

* the **reference** used for errors, at tight tolerances: the production rtol and
  atol times ``integrator.reference_tolerance_factor`` (default 0.01); its own
  convergence is shown by ``altraj bench tolerance``. It keeps its dense output, so
  errors are measured on a fine grid at any time;
* the **production** run, at the study's own tolerances (those every surrogate
  trajectory is integrated with). Its error against the reference is the metric's
  **floor**: a surrogate that were exact would still be that far off. It is stored
  with the reference (attributes ``floor_alt_pct``, ``floor_mach_pct``,
  ``floor_pct``) and reported next to every error.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from altraj.common.domain import OutOfDomainError
from altraj.common.errors import UserError
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.aero import AeroProvider, CountingProvider
from altraj.orchestrator.core.integration_error import with_tolerance
from altraj.orchestrator.core.metrics import ACCURACY_LEVELS_PCT, AccuracyMetric, accuracy_key
from altraj.orchestrator.core.rk45 import DenseSolution
from altraj.orchestrator.core.trajectory import Trajectory, integrate_trajectory
from altraj.orchestrator.store import TrajectoryArrays, read_trajectory, write_trajectory
from altraj.worker.models.representative import RepresentativeModel

REFERENCE_FORMAT = "altraj-reference-2"  # 2: tight tolerances, dense output, floor
SCENARIO_SECTIONS = ("vehicle", "initial", "control", "integrator", "domain", "accuracy")


class ReferenceError(UserError):
    """The direct trajectory cannot be computed for this scenario."""


@dataclass(frozen=True)
class DirectRun:
    """One direct integration with the exact model: the trajectory and its cost."""

    trajectory: Trajectory
    exact_calls: int
    wall_s: float


@dataclass(frozen=True)
class ReferenceRun:
    """The tight-tolerance reference (``trajectory``, its cost) and the floor of the
    error metric (``floor``: the production run's errors against it, [%])."""

    trajectory: TrajectoryArrays
    exact_calls: int
    rhs_evaluations: int
    wall_s: float
    status: str
    production_exact_calls: int
    floor: dict[str, float]


def scenario_hash(config: StudyConfig) -> str:
    """A short hash of everything that determines the exact trajectory."""
    parts = {k: config.model_dump(mode="json")[k] for k in SCENARIO_SECTIONS}
    parts["format"] = REFERENCE_FORMAT
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]


def as_arrays(traj: Trajectory) -> TrajectoryArrays:
    """The stored form of a trajectory, its dense output included."""
    dense = None if traj.dense is None else traj.dense.coefficients
    return TrajectoryArrays(t=traj.t, states=traj.states, z=traj.z, dense=dense)


def exact_model(config: StudyConfig, cost_s: float = 0.0) -> RepresentativeModel:
    """The representative model of the scenario's vehicle (``[vehicle]``)."""
    return RepresentativeModel(config.vehicle.to_vehicle(), cost_s=cost_s)


def dense_of(arrays: TrajectoryArrays) -> DenseSolution:
    """The continuous states of a stored trajectory (straight lines if it kept no
    interpolant: a file written before format 2)."""
    if arrays.dense is None:
        return DenseSolution.linear(arrays.t, arrays.states)
    return DenseSolution(arrays.t, arrays.states, arrays.dense)


def direct_run(
    config: StudyConfig, cost_s: float = 0.0, exact: AeroProvider | None = None
) -> DirectRun:
    """Integrate the scenario at its own tolerances with the exact model: the
    representative one, or ``exact`` (an adapter: ``altraj reference --adapter``)."""
    provider = CountingProvider(exact_model(config, cost_s) if exact is None else exact)
    start = time.perf_counter()
    try:
        traj = integrate_trajectory(config, provider)
    except OutOfDomainError as exc:  # e.g. a [domain] wider than the model's
        raise ReferenceError(f"the exact model refused a point: {exc}") from None
    wall = time.perf_counter() - start
    if traj.status == "no_trim":
        raise ReferenceError(f"the exact trajectory cannot be trimmed: {traj.message}")
    return DirectRun(traj, provider.calls, wall)


def metric_of(reference: TrajectoryArrays, config: StudyConfig) -> AccuracyMetric:
    """The error metric against a stored reference, with its floor when stored."""
    attrs = reference.attrs
    floor = (
        {k: float(attrs[f"floor_{k}"]) for k in ("alt_mean_pct", "mach_mean_pct", "error_pct")}
        if "floor_error_pct" in attrs
        else None
    )
    return AccuracyMetric(dense_of(reference), config.accuracy.grid_step_s, floor)


def compute_reference(
    config: StudyConfig, cost_s: float = 0.0, exact: AeroProvider | None = None
) -> ReferenceRun:
    """The tight-tolerance reference and the metric's floor (module docstring), with the
    representative model or ``exact``."""
    tight_config = with_tolerance(config, config.integrator.reference_tolerance_factor)
    tight = direct_run(tight_config, cost_s, exact)
    production = direct_run(config, cost_s, exact)
    traj = tight.trajectory
    arrays = as_arrays(traj)
    floor = AccuracyMetric(traj.solution, config.accuracy.grid_step_s).errors(
        production.trajectory.solution
    )
    arrays.attrs.update(
        {
            "exact_calls": tight.exact_calls,
            "rhs_evaluations": traj.rhs_evaluations,
            "wall_s": tight.wall_s,
            "status": traj.status,
            "scenario": scenario_hash(config),
            "rtol": config.integrator.rtol * config.integrator.reference_tolerance_factor,
            "production_exact_calls": production.exact_calls,
            "production_rhs_evaluations": production.trajectory.rhs_evaluations,
            "grid_step_s": config.accuracy.grid_step_s,
            **{f"floor_{k}": v for k, v in floor.items()},
        }
    )
    return ReferenceRun(
        arrays,
        tight.exact_calls,
        traj.rhs_evaluations,
        tight.wall_s,
        traj.status,
        production.exact_calls,
        floor,
    )


def save_reference(path: str | Path, run: ReferenceRun, config: StudyConfig) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = REFERENCE_FORMAT
        f.attrs["config"] = config.model_dump_json()
        write_trajectory(f.create_group("reference"), run.trajectory)
    tmp.replace(path)


def load_reference(path: str | Path) -> TrajectoryArrays:
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if "reference" not in f:
                raise ReferenceError(f"{path}: holds no /reference trajectory")
            return read_trajectory(f["reference"])
    except OSError as exc:
        raise ReferenceError(f"{path}: cannot read the reference: {exc}") from None


def cache_path(config: StudyConfig, directory: str | Path) -> Path:
    """Where :func:`cached_reference` keeps this scenario's reference in ``directory``."""
    return Path(directory) / f"reference-{scenario_hash(config)}.h5"


def cached_reference(config: StudyConfig, directory: str | Path) -> TrajectoryArrays:
    """The reference for this scenario, from ``directory`` if computed before."""
    path = cache_path(config, directory)
    if path.exists():
        try:
            return load_reference(path)
        except ReferenceError:
            path.unlink()  # a torn cache file is recomputed, never trusted
    run = compute_reference(config)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_reference(path, run, config)
    return run.trajectory


def state_summary(t: np.ndarray, states: np.ndarray, z: np.ndarray, k: int) -> dict[str, float]:
    """h [m], Mach, gamma [deg] and mass [kg] at step k of a stored trajectory."""
    return {
        "t_s": float(t[k]),
        "h_m": float(z[k, 0]),
        "mach": float(z[k, 1]),
        "gamma_deg": float(np.degrees(states[k, 2])),
        "mass_kg": float(states[k, 3]),
    }


def direct_sweep(
    config: StudyConfig, factors: list[float], metric: AccuracyMetric, cost_s: float = 0.0
) -> list[dict[str, Any]]:
    """Direct runs at the production rtol and atol times each of ``factors``: per run
    the tolerance, its cost (steps, RHS evaluations, exact calls) and its errors [%]
    against ``metric``'s reference (:meth:`AccuracyMetric.errors`). The fair baseline
    of "x times fewer calls" (issue 11): a looser direct run is cheaper too."""
    rows = []
    for factor in factors:
        run = direct_run(with_tolerance(config, factor), cost_s)
        traj = run.trajectory
        rows.append(
            {
                "factor": factor,
                "rtol": config.integrator.rtol * factor,
                "steps": len(traj.t) - 1,
                "rhs_evaluations": traj.rhs_evaluations,
                "exact_calls": run.exact_calls,
                "status": traj.status,
                **metric.errors(traj.solution),
            }
        )
    return rows


def cheapest_direct(
    rows: list[dict[str, Any]], levels_pct: tuple[float, ...] = ACCURACY_LEVELS_PCT
) -> dict[str, int | None]:
    """Per accuracy level (key :func:`accuracy_key`) the fewest exact calls of a run of
    :func:`direct_sweep` whose headline error is below it; None if no run is. The
    minimum over runs is the baseline's most favourable reading (a loose run that is
    accurate by luck counts), so ratios against it are conservative."""
    out: dict[str, int | None] = {}
    for level in levels_pct:
        calls = [r["exact_calls"] for r in rows if r["error_pct"] < level]
        out[accuracy_key(level)] = min(calls) if calls else None
    return out
