"""Distances between trajectories: the error against the reference (paper Sec. 4.4,
Fig. 13, measured without a floor: docs/benchmarks.md "Accuracy"), the headline
"calls to accuracy", and the change between successive surrogate trajectories that
the stagnation rule watches (paper Sec. 3.4).

Every comparison is made on values sampled on one common time grid by the caller,
from the integrator's dense output (``Trajectory.states_at`` in
:mod:`altraj.orchestrator.core.trajectory`), never from straight lines between
accepted steps up to 10 s apart: those alone are ~1e-3 relative off the true
trajectory (issue 11), above every figure we claim.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from altraj.common.atmosphere import atmosphere as standard_atmosphere
from altraj.orchestrator.core.dynamics import IDX_R, IDX_V, R_EARTH_M, Atmosphere
from altraj.orchestrator.core.rk45 import DenseSolution

ACCURACY_LEVELS_PCT: tuple[float, ...] = (0.1, 0.01, 0.001)
"""The thresholds [%] of :func:`calls_to_accuracy` (issue 11)."""


def accuracy_key(level_pct: float) -> str:
    """The JSON key of a threshold: 0.01 -> "0.01"."""
    return f"{level_pct:g}"


def _columns(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) or (N, n_vars) -> (N, n_vars) float array."""
    values = np.asarray(values, dtype=float)
    return values.reshape(values.shape[0], -1)


def accuracy_grid(t_end_s: float, step_s: float) -> NDArray[np.float64]:
    """The error grid [s]: 0, step, 2 step, ... below ``t_end_s``, and ``t_end_s``."""
    if not step_s > 0:
        raise ValueError(f"the grid step must be positive, got {step_s}")
    grid = np.arange(0.0, t_end_s, step_s)
    return np.append(grid[grid < t_end_s], t_end_s)


def resample_held(
    t_grid: NDArray[np.float64], t: NDArray[np.float64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Per-step values (N,) or (N, n_vars) at increasing times ``t`` (N,) [s] that have
    no interpolant (e.g. the trimmed elevator, stored only at the steps), on straight
    lines at ``t_grid`` (M,) [s] -> (M, n_vars); the end values held beyond the ends.
    States are sampled with their dense output instead (module docstring)."""
    t = np.asarray(t, dtype=float)
    cols = _columns(values)
    if cols.shape[0] != t.shape[0]:
        raise ValueError(f"{t.shape[0]} times but {cols.shape[0]} rows of values")
    return DenseSolution.linear(t, cols)(np.asarray(t_grid, dtype=float))


def mean_scaled_difference(
    values: NDArray[np.float64], baseline: NDArray[np.float64], scale: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Mean over rows (time) of |values - baseline| / scale, per column -> (n_vars,).

    ``values`` and ``baseline`` are (N, n_vars) on the same grid; ``scale`` broadcasts
    against them: (N, n_vars) for a pointwise relative difference, (n_vars,) for one
    scale per variable. The scale must be nonzero (callers choose it).
    """
    return np.mean(np.abs(_columns(values) - _columns(baseline)) / scale, axis=0)


def mean_relative_error_pct(
    reference_values: NDArray[np.float64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Mean relative error [%] of a trajectory against the reference (paper Fig. 13):
    the mean over the grid of 100 |x - x_ref| / |x_ref| per column.

    ``reference_values`` and ``values`` are (M,) or (M, n_vars) on the same grid (pass
    altitude and Mach: they never vanish). A trajectory that ended early is sampled
    with its last state held, so it counts as wrong there. Returns (n_vars,) [%].
    """
    reference = _columns(reference_values)
    if np.any(reference == 0.0):
        raise ValueError("the reference vanishes somewhere: its relative error is undefined")
    return 100.0 * mean_scaled_difference(values, reference, np.abs(reference))


def headline_error_pct(alt_pct: float, mach_pct: float) -> float:
    """The one error the headline uses: the larger of the mean relative errors [%] of
    altitude and Mach (a trajectory is as good as its worse variable)."""
    return max(float(alt_pct), float(mach_pct))


def calls_to_accuracy(
    calls: Sequence[int],
    errors_pct: Sequence[float],
    levels_pct: Sequence[float] = ACCURACY_LEVELS_PCT,
) -> dict[str, int | None]:
    """Exact calls to get and stay below each level [%] (the headline metric).

    ``calls`` and ``errors_pct`` are a study's history, one entry per iteration in
    order (the exact calls made when that iteration's surrogate was fitted and its
    headline error, :func:`headline_error_pct`). For a level p the result is
    ``calls[k]`` for the first k with errors[j] < p for every j >= k, i.e. from which
    on the study stayed below p until it stopped; ``None`` if its last error is not
    below p (never reached, or lost again). Keys: :func:`accuracy_key`.
    """
    if len(calls) != len(errors_pct):
        raise ValueError(f"{len(calls)} call counts but {len(errors_pct)} errors")
    out: dict[str, int | None] = {}
    for level in levels_pct:
        first: int | None = None
        for c, e in zip(reversed(calls), reversed(errors_pct), strict=True):
            if not (math.isfinite(e) and e < level):
                break
            first = int(c)
        out[accuracy_key(level)] = first
    return out


def flight_values(
    states: NDArray[np.float64], atmosphere: Atmosphere = standard_atmosphere
) -> NDArray[np.float64]:
    """(M, 2) altitude h [m] and Mach M [-] = v / a(h) of states (M, 5), not clamped to
    the domain: the variables of the accuracy metric and of the stagnation rule."""
    h = states[:, IDX_R] - R_EARTH_M
    a = np.array([atmosphere(float(x))[3] for x in h])
    return np.column_stack([h, states[:, IDX_V] / a])


class AccuracyMetric:
    """Errors of trajectories against one reference on one grid (issue 11).

    The grid is :func:`accuracy_grid` over the reference's span [0, t_end] with
    ``grid_step_s``; the reference's altitude and Mach there come from its dense
    output, computed once. :meth:`errors` samples a trajectory's dense output on the
    same grid (its last state held beyond its end). ``floor`` is the metric's own
    floor when known: the same errors of the production-tolerance direct run against
    the tight-tolerance reference (:mod:`altraj.orchestrator.reference`); a surrogate
    trajectory, integrated at the production tolerance, cannot be told apart from the
    exact one below it.
    """

    def __init__(
        self,
        reference: DenseSolution,
        grid_step_s: float,
        floor: dict[str, float] | None = None,
        atmosphere: Atmosphere = standard_atmosphere,
    ) -> None:
        self.grid = accuracy_grid(float(reference.t[-1]), grid_step_s)
        self.grid_step_s = float(grid_step_s)
        self.atmosphere = atmosphere
        self.reference_values = flight_values(reference(self.grid), atmosphere)
        self.floor = floor

    def errors(self, solution: DenseSolution) -> dict[str, float]:
        """{"alt_mean_pct", "mach_mean_pct", "error_pct"} [%] of a trajectory's
        continuous states: the mean relative errors and the headline (the larger)."""
        values = flight_values(solution(self.grid), self.atmosphere)
        alt, mach = mean_relative_error_pct(self.reference_values, values).tolist()
        return {
            "alt_mean_pct": alt,
            "mach_mean_pct": mach,
            "error_pct": headline_error_pct(alt, mach),
        }


def trajectory_change(current: NDArray[np.float64], previous: NDArray[np.float64]) -> float:
    """Mean normalised difference between two trajectories on the same grid (Sec. 3.4).

    ``current`` and ``previous`` are (N, n_vars). Each variable is divided by its own
    scale, the mean absolute value of the *current* trajectory's column, so that
    altitude [m] and Mach [-] weigh alike and a variable that crosses zero (the
    flight-path angle) does not blow up as a pointwise relative difference would. A
    column that is identically zero is compared in its own units (scale 1). Returns
    the mean over time and variables (dimensionless).
    """
    scale = np.mean(np.abs(_columns(current)), axis=0)
    scale = np.where(scale > 0.0, scale, 1.0)
    return float(np.mean(mean_scaled_difference(current, previous, scale)))
