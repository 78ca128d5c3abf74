"""Results of a study as named, unit-labelled tables (pandas DataFrames).

:func:`load_study` reads a study store (snapshot merged with its journal, as
``--resume`` and ``altraj report`` do) into a :class:`StudyTables`:

* ``doe``: one row per finished exact call (inputs, outputs, job bookkeeping);
* ``iterations``: one row per iteration of the loop (calls, change, max std, errors);
* ``trajectories``: every iteration's surrogate trajectory, long format, one row per
  accepted RK45 step, keyed by ``iteration``;
* ``reference``: the direct reference trajectory, when the store holds one.

Column names carry their unit as a suffix (``h_m``, ``alpha_deg``, ``mdot_air_kg_s``);
each DataFrame's ``attrs["units"]`` maps every column to its unit ("-": none). pandas
is an optional dependency: ``pip install 'altraj[data]'`` (docs/python.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from altraj.common.domain import Y_NAMES, Y_UNITS, Z_NAMES, Z_UNITS
from altraj.common.errors import UserError

if TYPE_CHECKING:
    import pandas as pd

    from altraj.orchestrator.store import StudyRecord, TrajectoryArrays

STATE_COLUMNS = (
    ("r_m", "m"),
    ("v_m_s", "m/s"),
    ("gamma_rad", "rad"),
    ("mass_kg", "kg"),
    ("downrange_m", "m"),
)


def _col(name: str, unit: str) -> str:
    """``h`` + ``m`` -> ``h_m``; unitless names stay as they are."""
    return name if unit == "-" else f"{name}_{unit.replace('/', '_')}"


Z_COLUMNS = tuple((_col(n, u), u) for n, u in zip(Z_NAMES, Z_UNITS, strict=True))
Y_COLUMNS = tuple((_col(n, u), u) for n, u in zip(Y_NAMES, Y_UNITS, strict=True))
STD_COLUMNS = tuple((f"std_{c}", u) for c, u in Y_COLUMNS)


def _pandas() -> Any:
    try:
        import pandas
    except ImportError:
        raise UserError(
            "load_study needs pandas: pip install 'altraj[data]' (or pip install pandas)"
        ) from None
    return pandas


def _frame(columns: dict[str, Any], units: dict[str, str]) -> pd.DataFrame:
    df = _pandas().DataFrame(columns)
    df.attrs["units"] = {c: units.get(c, "-") for c in df.columns}
    return df


def _matrix(values: np.ndarray, names: tuple[tuple[str, str], ...]) -> dict[str, np.ndarray]:
    values = np.asarray(values, dtype=float).reshape(-1, len(names))
    return {name: values[:, j] for j, (name, _) in enumerate(names)}


def doe_table(record: StudyRecord) -> pd.DataFrame:
    """The finished exact calls, in finishing order (NaN outputs on failed rows)."""
    n = len(record.doe)
    y = np.array([np.full(len(Y_NAMES), np.nan) if r.y is None else r.y for r in record.doe])
    columns: dict[str, Any] = {
        "job_id": [r.job_id for r in record.doe],
        "iteration": np.array([r.iteration for r in record.doe], dtype=int),
        **_matrix(np.array([r.z for r in record.doe]).reshape(n, len(Z_NAMES)), Z_COLUMNS),
        **_matrix(y.reshape(n, len(Y_NAMES)), Y_COLUMNS),
        "status": ["ok" if r.ok else "failed" for r in record.doe],
        "failure_class": [r.failure_class for r in record.doe],
        "attempt": np.array([r.attempt for r in record.doe], dtype=int),
        "worker": [r.worker for r in record.doe],
        "wall_s": np.array([r.wall_s for r in record.doe], dtype=float),
    }
    return _frame(columns, {**dict(Z_COLUMNS), **dict(Y_COLUMNS), "wall_s": "s"})


def iterations_table(record: StudyRecord) -> pd.DataFrame:
    """One row per iteration: exact calls so far, stagnation change (NaN while
    undefined), max GP std per output, trajectory end, errors against the reference."""
    its = record.iterations

    def attr(name: str) -> np.ndarray:
        return np.array([float(it.trajectory.attrs.get(name, np.nan)) for it in its])

    max_std = np.array([it.max_std for it in its]).reshape(len(its), len(Y_NAMES))
    columns: dict[str, Any] = {
        "iteration": np.array([it.index for it in its], dtype=int),
        "exact_calls": np.array([it.n_calls for it in its], dtype=int),
        "change": np.array([np.nan if np.isinf(it.change) else it.change for it in its]),
        **{f"max_{c}": max_std[:, j] for j, (c, _) in enumerate(STD_COLUMNS)},
        "t_end_s": np.array([float(it.trajectory.t[-1]) for it in its]),
        "trajectory_status": [str(it.trajectory.attrs.get("status", "")) for it in its],
        "alt_mean_pct": attr("alt_mean_pct"),
        "mach_mean_pct": attr("mach_mean_pct"),
        "fit_s": np.array([it.fit_s for it in its]),
        "trajectory_s": np.array([it.trajectory_s for it in its]),
    }
    units = {f"max_{c}": u for c, u in STD_COLUMNS}
    units.update(t_end_s="s", alt_mean_pct="%", mach_mean_pct="%", fit_s="s", trajectory_s="s")
    return _frame(columns, units)


def _trajectory_columns(traj: TrajectoryArrays) -> dict[str, Any]:
    columns: dict[str, Any] = {
        "t_s": np.asarray(traj.t, dtype=float),
        **_matrix(traj.states, STATE_COLUMNS),
        **_matrix(traj.z, Z_COLUMNS),
    }
    if traj.std is not None:
        columns.update(_matrix(traj.std, STD_COLUMNS))
    return columns


TRAJECTORY_UNITS = {"t_s": "s", **dict(STATE_COLUMNS), **dict(Z_COLUMNS), **dict(STD_COLUMNS)}


def trajectories_table(record: StudyRecord) -> pd.DataFrame:
    """Every iteration's surrogate trajectory, one row per accepted step."""
    parts = [
        {"iteration": np.full(len(it.trajectory.t), it.index), **_trajectory_columns(it.trajectory)}
        for it in record.iterations
    ]
    keys = list(parts[0]) if parts else ["iteration", *TRAJECTORY_UNITS]
    columns = {k: np.concatenate([p[k] for p in parts]) if parts else [] for k in keys}
    return _frame(columns, TRAJECTORY_UNITS)


def reference_table(record: StudyRecord) -> pd.DataFrame | None:
    """The direct reference trajectory, or None when the store has none."""
    if record.reference is None:
        return None
    return _frame(_trajectory_columns(record.reference), TRAJECTORY_UNITS)


@dataclass
class StudyTables:
    """A study's results as DataFrames (module docstring); ``repr`` shows the DoE."""

    path: Path
    study: str
    strategy: str
    stop_reason: str
    doe: pd.DataFrame
    iterations: pd.DataFrame
    trajectories: pd.DataFrame
    reference: pd.DataFrame | None
    config: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        stop = self.stop_reason or "not stopped"
        head = (
            f"study {self.study!r} ({self.strategy}) in {self.path}: {len(self.doe)} exact "
            f"calls, {len(self.iterations)} iterations, {stop}\n"
            f"tables: .doe .iterations .trajectories .reference; units in df.attrs['units']\n"
            f"doe:\n"
        )
        return head + self.doe.to_string(max_rows=12, max_cols=12)


def load_study(path: str | Path) -> StudyTables:
    """Read a study store (``FILE.h5`` and its journal) into :class:`StudyTables`."""
    from altraj.orchestrator.store import load_study as load_record

    _pandas()  # one clear message before reading anything
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such study store")
    record = load_record(path)
    return StudyTables(
        path=path,
        study=record.study,
        strategy=record.strategy,
        stop_reason=record.stop_reason,
        doe=doe_table(record),
        iterations=iterations_table(record),
        trajectories=trajectories_table(record),
        reference=reference_table(record),
        config=json.loads(record.config_json),
        provenance=record.provenance,
    )
