"""What a report is drawn from: the study store (snapshot merged with its journal),
the reference trajectory, the per-iteration errors, the optional trajectory bands,
and the optional robustness benchmark (docs/report.md gives its JSON schema)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from altraj.common.errors import UserError
from altraj.orchestrator.store import StudyRecord, TrajectoryArrays, load_study

Band = tuple[NDArray[np.float64], NDArray[np.float64]]
QUARTILE_KEYS = ("median", "q25", "q75")


@dataclass(frozen=True)
class Quartiles:
    """Median and 25 / 75 % quantiles of an error [%] at each number of exact calls."""

    median: NDArray[np.float64]
    q25: NDArray[np.float64]
    q75: NDArray[np.float64]


@dataclass(frozen=True)
class StrategyRobustness:
    """One strategy of the robustness benchmark: errors against exact calls."""

    calls: NDArray[np.float64]
    alt: Quartiles
    mach: Quartiles


@dataclass(frozen=True)
class Robustness:
    """The robustness benchmark (paper Fig. 13), strategy name -> curves."""

    strategies: dict[str, StrategyRobustness]
    reference_rhs_evaluations: int | None = None


@dataclass
class ReportData:
    """Everything the figures and the summary page need.

    ``errors`` is (n_iterations, 2): mean relative error [%] of altitude and Mach of
    each iteration's trajectory against the reference, NaN where unknown.
    ``bands`` maps an iteration index to its (band_lo, band_hi), when stored.
    """

    path: Path
    record: StudyRecord
    reference: TrajectoryArrays | None
    reference_source: str
    errors: NDArray[np.float64]
    bands: dict[int, Band] = field(default_factory=dict)
    robustness: Robustness | None = None
    floor: tuple[float, float] | None = None  # metric floor [%] (altitude, Mach)


def load_report_data(
    study: str | Path, reference: str | Path | None = None, robustness: str | Path | None = None
) -> ReportData:
    """Read a study for its report; a bad input raises a one-line :class:`UserError`.

    With ``reference`` the errors are recomputed against that trajectory; otherwise
    they come from the iteration attributes, or from the store's own reference.
    """
    from altraj.orchestrator.reference import load_reference

    path = Path(study)
    if not path.exists():
        raise UserError(f"{path}: no such study store")
    record = load_study(path)
    if not record.iterations:
        raise UserError(f"{path}: the study has no iterations yet, nothing to report")
    given = load_reference(reference) if reference is not None else None
    ref = given if given is not None else record.reference
    source = f"{reference}" if given is not None else ("study store" if ref is not None else "")
    return ReportData(
        path=path,
        record=record,
        reference=ref,
        reference_source=source,
        errors=iteration_errors(record, ref, recompute=given is not None),
        bands=bands_of(record),
        robustness=load_robustness(robustness) if robustness is not None else None,
        floor=metric_floor(ref),
    )


def metric_floor(reference: TrajectoryArrays | None) -> tuple[float, float] | None:
    """The floor of the error metric [%] (altitude, Mach) stored with the reference
    (orchestrator/reference.py: the production-tolerance direct run measured against
    the tight reference; a surrogate that were exact would still be that far off), or
    None when the reference holds none (e.g. a reference from another code)."""
    if reference is None or "floor_alt_mean_pct" not in reference.attrs:
        return None
    attrs = reference.attrs
    return float(attrs["floor_alt_mean_pct"]), float(attrs["floor_mach_mean_pct"])


def iteration_errors(
    record: StudyRecord, reference: TrajectoryArrays | None, recompute: bool
) -> NDArray[np.float64]:
    """(n_iterations, 2) altitude and Mach mean relative errors [%], NaN if unknown.

    The stored ``alt_mean_pct`` / ``mach_mean_pct`` attributes are used unless
    ``recompute`` is set or they are absent; then the errors are computed against
    ``reference`` when there is one.
    """
    from altraj.orchestrator.study import reference_errors

    rows = []
    for it in record.iterations:
        attrs = it.trajectory.attrs
        if not recompute and "alt_mean_pct" in attrs and "mach_mean_pct" in attrs:
            errors: dict[str, Any] = attrs
        elif reference is not None:
            errors = reference_errors(reference, it.trajectory)
        else:
            errors = {"alt_mean_pct": math.nan, "mach_mean_pct": math.nan}
        rows.append((float(errors["alt_mean_pct"]), float(errors["mach_mean_pct"])))
    return np.array(rows, dtype=float).reshape(-1, 2)


def bands_of(record: StudyRecord) -> dict[int, Band]:
    """The trajectory bands ``band_lo`` / ``band_hi`` (N, k) of each iteration that has
    both, by iteration index; an empty dict when the study has none."""
    bands: dict[int, Band] = {}
    for it in record.iterations:
        lo, hi = it.trajectory.band_lo, it.trajectory.band_hi
        if lo is not None and hi is not None:
            bands[it.index] = (lo.reshape(lo.shape[0], -1), hi.reshape(hi.shape[0], -1))
    return bands


def _series(obj: dict[str, Any], key: str, where: str, n: int | None) -> NDArray[np.float64]:
    """``obj[key]`` as a float array (null -> NaN) of length ``n`` when given."""
    values = obj.get(key)
    if not isinstance(values, list):
        raise UserError(f"{where}: '{key}' must be a list of numbers")
    try:
        array = np.array([math.nan if v is None else float(v) for v in values])
    except (TypeError, ValueError):
        raise UserError(f"{where}: '{key}' must be a list of numbers") from None
    if n is not None and len(array) != n:
        raise UserError(f"{where}: '{key}' has {len(array)} values, 'calls' has {n}")
    return array


def _strategy_robustness(obj: Any, where: str) -> StrategyRobustness:
    if not isinstance(obj, dict):
        raise UserError(f"{where}: must be an object")
    calls = _series(obj, "calls", where, None)

    def quartiles(var: str) -> Quartiles:
        return Quartiles(
            *(_series(obj, f"{var}_{key}", where, len(calls)) for key in QUARTILE_KEYS)
        )

    return StrategyRobustness(calls=calls, alt=quartiles("alt"), mach=quartiles("mach"))


def load_robustness(path: str | Path) -> Robustness:
    """Read the JSON of ``altraj bench robustness``; a bad file is a one-line error."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise UserError(f"{path}: cannot read the robustness file: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not a JSON file: {exc}") from None
    strategies = doc.get("strategies") if isinstance(doc, dict) else None
    if not isinstance(strategies, dict) or not strategies:
        raise UserError(f"{path}: needs a non-empty 'strategies' object")
    n_ref = doc.get("reference_rhs_evaluations")
    if n_ref is not None and not isinstance(n_ref, int):
        raise UserError(f"{path}: 'reference_rhs_evaluations' must be an integer")
    return Robustness(
        strategies={
            name: _strategy_robustness(obj, f"{path}: strategies.{name}")
            for name, obj in strategies.items()
        },
        reference_rhs_evaluations=n_ref,
    )
