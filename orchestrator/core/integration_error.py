"""The surrogate trajectory's own integration error: the error term the GP estimate omits.

Why. The linearised estimate (:mod:`~altraj.orchestrator.core.error_estimate`)
propagates the GPs' error, but the mean trajectory is an adaptive RK45 solution at the
study's tolerances, while the truth it is scored against is the exact model at the
reference tolerances (``integrator.reference_tolerance_factor`` times tighter,
:mod:`altraj.orchestrator.reference`). Measured on the example ascent (20 seeds, gp
studies, iterations 5 onward, docs/band.md): once the GPs are good the mean
trajectory's discretisation error (RMS 0.05 m in h) is as large as the GP part of the
error, and the nominal 90 % band held the truth at 80 % of the nodes after the
stagnation point, while the GP part alone (the truth minus the same surrogate flown at
the reference tolerances) was covered at 89 %; with this term, 94 %.

Model. The same surrogate is flown again at the reference tolerances; the difference
b(t_i) = q_tight(t_i) - q(t_i) (q = h [m], Mach [-]) at the estimate's nodes is the
production run's discretisation error to within the tight run's own (about
``factor`` times smaller: the global error of an error-per-step controlled RK45 scales
with the tolerance; Hairer, Norsett & Wanner, Solving ODEs I, Sec. II.4). It enters the
error covariance as the rank-one term b b^T per variable: the measured shape and size,
fully correlated in time, zero-mean, so that the estimate stays the error distribution
of the trajectory the study delivers (the mean trajectory), not of a better one. Cost:
one more surrogate trajectory at tighter tolerances (1.3x the mean trajectory on the
climb-cruise scenario at factor 0.01: 52 steps against 43).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from altraj.common.atmosphere import atmosphere as standard_atmosphere
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.core.aero import AeroProvider
from altraj.orchestrator.core.dynamics import Atmosphere
from altraj.orchestrator.core.metrics import flight_values
from altraj.orchestrator.core.trajectory import integrate_trajectory

Array = NDArray[np.float64]


def with_tolerance(config: StudyConfig, factor: float) -> StudyConfig:
    """The config with rtol and every atol multiplied by ``factor``."""
    data = config.model_dump(mode="json")
    data["integrator"]["rtol"] = config.integrator.rtol * factor
    data["integrator"]["atol"] = [a * factor for a in config.integrator.atol]
    return parse_config(data, "tolerance sweep")


def discretisation_error(
    config: StudyConfig,
    provider: AeroProvider,
    t: Array,
    values: Array,
    atmosphere: Atmosphere = standard_atmosphere,
) -> Array:
    """(N, 2) b = (h [m], Mach [-]) of ``provider`` flown at the reference tolerances
    minus ``values`` (N, 2), the same quantities of the trajectory flown on it at the
    study's tolerances, at times ``t`` (N,) [s] (module docstring). A tight run that
    ends earlier holds its last state (:meth:`Trajectory.states_at`)."""
    tight = with_tolerance(config, config.integrator.reference_tolerance_factor)
    trajectory = integrate_trajectory(tight, provider, atmosphere)
    return flight_values(trajectory.states_at(t), atmosphere) - values


def rank_one_covariance(b: Array) -> Array:
    """(2, N, N) the covariance b_q b_q^T of each column q of ``b`` (N, 2)."""
    return np.einsum("iq,kq->qik", b, b)
