"""An error bar on the trajectory: the GP uncertainty propagated through the dynamics.

M pathwise posterior samples of the GP bank (:mod:`altraj.orchestrator.core.samples`) are
each flown through the *same* trimmed dynamics and RK45 as the mean
(:func:`altraj.orchestrator.core.trajectory.integrate_trajectory`), each with its own
adaptive steps. On a common time grid (the study's ``linspace(0, t_final, 201)``,
or the mean trajectory's t_k) the band is the pair of empirical quantiles
(default 5 % and 95 %) of the M sample trajectories, per variable; a sample that
ended early (left the domain, ran out of propellant, could not trim) holds its last
state (:func:`altraj.orchestrator.core.metrics.resample_held`), as the error metrics do.

The band's scalar size is its relative width

    w = max_t max_{v in (h, M)} (hi_v(t) - lo_v(t)) / |median_v(t)|,

and the "band" stop rule (:class:`altraj.orchestrator.core.stop_rules.NarrowBand`) stops
once w < ``stop.band_tolerance``: a statement about the surrogate's own uncertainty in
the trajectory, where the paper's stagnation rule (Sec. 3.4) only says the trajectory
stopped moving between iterations, which it also does when infill stalls far from the
truth. "band+stagnation" asks for both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_ALPHA, IDX_H, IDX_MACH
from altraj.orchestrator.config import StopConfig, StudyConfig
from altraj.orchestrator.core.dynamics import IDX_DOWNRANGE, IDX_GAMMA, IDX_MASS, IDX_V
from altraj.orchestrator.core.gp import GPBank
from altraj.orchestrator.core.metrics import resample_held
from altraj.orchestrator.core.samples import DEFAULT_FEATURES, draw_posterior_samples
from altraj.orchestrator.core.stop_rules import make_stop_rule
from altraj.orchestrator.core.trajectory import Trajectory, integrate_trajectory

Array = NDArray[np.float64]

BAND_VARIABLES: tuple[str, ...] = ("h", "mach", "alpha", "v", "gamma", "mass", "downrange")
"""Columns of a band: the first three are the first three columns of z (the store's
``band_lo`` / ``band_hi`` convention, docs/report.md), then the other states."""
BAND_UNITS: tuple[str, ...] = ("m", "-", "deg", "m/s", "rad", "kg", "m")
WIDTH_COLUMNS = (0, 1)
"""Columns (h, Mach) whose relative width the stop rule watches."""
N_STORED = 3
"""Columns of a band written to the store: h, Mach, alpha (z's first three)."""
DEFAULT_SAMPLES = 32
"""Sample trajectories when the stop rule needs a band and ``stop.band_samples`` is 0."""


def band_variables(trajectory: Trajectory) -> Array:
    """(N, 7) values of :data:`BAND_VARIABLES` at a trajectory's steps, store units."""
    z, x = trajectory.z, trajectory.states
    return np.column_stack(
        [z[:, [IDX_H, IDX_MACH, IDX_ALPHA]], x[:, [IDX_V, IDX_GAMMA, IDX_MASS, IDX_DOWNRANGE]]]
    )


@dataclass(frozen=True)
class BandResult:
    """Quantile band of M sample trajectories on the times ``t`` (N,) [s].

    ``lo``, ``median``, ``hi`` are (N, 7), columns :data:`BAND_VARIABLES` in
    :data:`BAND_UNITS`; ``quantiles`` the (lower, upper) probabilities; ``statuses``
    how each sample trajectory ended (``"final_time"``, ``"left_domain:h"``, ...).
    """

    t: Array
    lo: Array
    median: Array
    hi: Array
    quantiles: tuple[float, float]
    statuses: tuple[str, ...]

    @property
    def n_samples(self) -> int:
        return len(self.statuses)

    @property
    def relative_width_profile(self) -> Array:
        """(N, 2) (hi - lo) / |median| of h and Mach at each time [-]."""
        cols = list(WIDTH_COLUMNS)
        return (self.hi[:, cols] - self.lo[:, cols]) / np.abs(self.median[:, cols])

    @property
    def relative_width(self) -> float:
        """max over time of :attr:`relative_width_profile`, h and Mach [-]."""
        return float(np.max(self.relative_width_profile))

    def contains(self, values: Array, columns: Sequence[int] = WIDTH_COLUMNS) -> NDArray[np.bool_]:
        """(N, k) whether ``values`` (N, k) on ``t`` lie in [lo, hi] of ``columns``."""
        cols = list(columns)
        values = np.asarray(values, dtype=float).reshape(len(self.t), len(cols))
        return (values >= self.lo[:, cols]) & (values <= self.hi[:, cols])


def band_from_trajectories(
    trajectories: Sequence[Trajectory],
    t_grid: Array,
    quantiles: tuple[float, float] = (0.05, 0.95),
) -> BandResult:
    """Empirical quantiles (``np.quantile``, linear) of trajectories on ``t_grid`` (N,).

    Each trajectory is resampled with :func:`resample_held` (held beyond its end).
    Raises ValueError for fewer than two trajectories or quantiles not in
    0 < lower < upper < 1.
    """
    lower, upper = quantiles
    if len(trajectories) < 2:
        raise ValueError(f"a band needs at least 2 sample trajectories, got {len(trajectories)}")
    if not 0.0 < lower < upper < 1.0:
        raise ValueError(f"band quantiles must satisfy 0 < lower < upper < 1, got {quantiles}")
    t_grid = np.asarray(t_grid, dtype=float)
    stack = np.stack([resample_held(t_grid, tr.t, band_variables(tr)) for tr in trajectories])
    lo, median, hi = np.quantile(stack, (lower, 0.5, upper), axis=0)
    return BandResult(
        t_grid, lo, median, hi, (lower, upper), tuple(tr.status for tr in trajectories)
    )


def sample_trajectories(
    config: StudyConfig,
    bank: GPBank,
    n_samples: int,
    seed: int | Sequence[int] = 0,
    n_features: int = DEFAULT_FEATURES,
    banks: Sequence[GPBank] = (),
) -> list[Trajectory]:
    """M = ``n_samples`` trajectories, each on one posterior sample of the fitted ``bank``
    (or of the hyperparameter-draw ``banks`` in turn), through the same dynamics, trim
    and integrator as the mean trajectory."""
    samples = draw_posterior_samples(bank, n_samples, seed, n_features, banks)
    return [integrate_trajectory(config, sample) for sample in samples]


def trajectory_band(
    config: StudyConfig,
    bank: GPBank,
    n_samples: int,
    t_grid: Array,
    seed: int | Sequence[int] = 0,
    quantiles: tuple[float, float] = (0.05, 0.95),
    n_features: int = DEFAULT_FEATURES,
) -> BandResult:
    """The band of :func:`sample_trajectories` on ``t_grid`` (N,) [s]."""
    trajectories = sample_trajectories(config, bank, n_samples, seed, n_features)
    return band_from_trajectories(trajectories, t_grid, quantiles)


def band_samples(config: StopConfig) -> int:
    """M to fly per iteration: ``band_samples``, or :data:`DEFAULT_SAMPLES` when the rule
    needs a band and none was asked for; 0 means no band."""
    if config.band_samples > 0:
        return config.band_samples
    return DEFAULT_SAMPLES if make_stop_rule(config).needs_band else 0
