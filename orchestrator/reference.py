"""The direct reference trajectory: RK45 with the exact model in the loop.

Computed in-process with the representative model, counted (every exact call,
trim iterations included), and cached in an HDF5 file keyed by a hash of the
scenario (vehicle, initial state, control law, integrator, domain), so that a
series of studies computes it once.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from altraj.common.errors import UserError
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.aero import AeroProvider, CountingProvider
from altraj.orchestrator.core.trajectory import Trajectory, integrate_trajectory
from altraj.orchestrator.store import TrajectoryArrays, read_trajectory, write_trajectory
from altraj.worker.models.representative import RepresentativeModel

REFERENCE_FORMAT = "altraj-reference-1"
SCENARIO_SECTIONS = ("vehicle", "initial", "control", "integrator", "domain")


class ReferenceError(UserError):
    """The direct trajectory cannot be computed for this scenario."""


@dataclass(frozen=True)
class ReferenceRun:
    trajectory: TrajectoryArrays
    exact_calls: int
    rhs_evaluations: int
    wall_s: float
    status: str


def scenario_hash(config: StudyConfig) -> str:
    """A short hash of everything that determines the exact trajectory."""
    parts = {k: config.model_dump(mode="json")[k] for k in SCENARIO_SECTIONS}
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]


def as_arrays(traj: Trajectory) -> TrajectoryArrays:
    return TrajectoryArrays(t=traj.t, states=traj.states, z=traj.z)


def compute_reference(
    config: StudyConfig, cost_s: float = 0.0, exact: AeroProvider | None = None
) -> ReferenceRun:
    """Integrate the scenario with the exact model: the representative one, or
    ``exact`` (e.g. an adapter, ``altraj reference --adapter``)."""
    provider = CountingProvider(RepresentativeModel(cost_s=cost_s) if exact is None else exact)
    start = time.perf_counter()
    traj = integrate_trajectory(config, provider)
    wall = time.perf_counter() - start
    if traj.status == "no_trim":
        raise ReferenceError(f"the exact trajectory cannot be trimmed: {traj.message}")
    arrays = as_arrays(traj)
    arrays.attrs.update(
        {
            "exact_calls": provider.calls,
            "rhs_evaluations": traj.rhs_evaluations,
            "wall_s": wall,
            "status": traj.status,
            "scenario": scenario_hash(config),
        }
    )
    return ReferenceRun(arrays, provider.calls, traj.rhs_evaluations, wall, traj.status)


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


def cached_reference(config: StudyConfig, directory: str | Path) -> TrajectoryArrays:
    """The reference for this scenario, from ``directory`` if computed before."""
    path = Path(directory) / f"reference-{scenario_hash(config)}.h5"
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
