"""One trajectory of the trimmed dynamics, on the exact model or on a surrogate.

:func:`integrate_trajectory` runs the Dormand-Prince integrator of
:mod:`altraj.orchestrator.core.rk45` from t = 0 to the configured final time and keeps,
at every accepted step t_k, the state and the aero input z(t_k) (the FSAL stage's,
so no extra aero call). It ends early, at the located crossing, when

* the propellant runs out (m = dry mass): status ``"propellant_exhausted"``;
* h, M or alpha leaves the configured domain: ``"left_domain:h"``,
  ``"left_domain:mach"``, ``"left_domain:alpha"``;

* the elevator cannot trim (``"no_trim"``): a :class:`~altraj.orchestrator.core.trim.TrimError`
  at any Runge-Kutta stage marks the boundary of the trimmable region; the integrator
  bisects its step towards it (:mod:`altraj.orchestrator.core.rk45`, "Boundaries") and
  the trajectory ends at an accepted, trimmed step within :data:`TRIM_BOUNDARY_TOL_S`
  of the first untrimmable time. The message says where and why (the flight condition
  and Cm at both ends of the elevator range); on a surrogate it says the surrogate is
  poor there, and the caller decides whether it is an error;

or at the last accepted step when the step size collapses (``"integrator_failed"``).
Otherwise ``"final_time"``. The trajectory keeps the integrator's dense output, so its
states are known at any time (:meth:`Trajectory.states_at`), not only at the steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from altraj.common.atmosphere import AltitudeOutOfRange
from altraj.common.atmosphere import atmosphere as standard_atmosphere
from altraj.common.domain import IDX_ALPHA, IDX_DELTA, IDX_FAR, IDX_MACH, IDX_MPROP
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.aero import AeroProvider, CountingProvider
from altraj.orchestrator.core.dynamics import (
    IDX_DOWNRANGE,
    IDX_GAMMA,
    IDX_MASS,
    IDX_R,
    IDX_V,
    R_EARTH_M,
    Atmosphere,
    TrimmedDynamics,
    initial_state,
)
from altraj.orchestrator.core.rk45 import DenseSolution, Guard, Solution, integrate
from altraj.orchestrator.core.trim import TrimError

GUARDED = ((0, "h", " m"), (1, "mach", ""), (2, "alpha", " deg"))
"""(index in :meth:`TrimmedDynamics.flight_condition`, z name, unit as printed) of the
variables whose domain bounds end a trajectory, in the order of ``dynamics.bounds``."""

STAGE_FAILURES = (TrimError, AltitudeOutOfRange)
"""Failures of one right-hand-side evaluation that end a trajectory instead of the
decision. An untrimmable elevator is a boundary: the step is shrunk towards it (rk45
``boundary``) and the trajectory ends there as ``no_trim``. A stage outside the
atmosphere table (a wild surrogate throwing one Runge-Kutta stage far outside the
corridor) is not bisected, since near such a discontinuity the step would shrink
without end; the trajectory ends at its last accepted step as leaving the domain in
altitude, and the infill along it corrects the surrogate there."""

TRIM_BOUNDARY_TOL_S = 1e-3
"""How closely [s] the end of the trimmable region is located (1.8 m of flight at
1.8 km/s). Each halving of the step costs one attempt (<= 6 right-hand sides), about
log2(max_step / tol) ~ 13 of them from a 10 s step."""


@dataclass(frozen=True)
class Trajectory:
    """Accepted step times ``t`` (N,) [s] from 0, ``states`` (N, 5) (r [m], v [m/s],
    gamma [rad], m [kg], downrange [m]), aero inputs ``z`` (N, 6) at those times
    (delta NaN where the trim failed), termination ``status`` and ``message``, the
    counts: right-hand-side evaluations and aero calls (rows; trim included), and the
    continuous solution ``dense`` (straight lines between the steps when not given)."""

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    z: NDArray[np.float64]
    status: str
    message: str
    rhs_evaluations: int
    aero_calls: int
    dense: DenseSolution | None = None

    @property
    def solution(self) -> DenseSolution:
        """The continuous states: the dense output, or straight lines if none was kept."""
        return self.dense or DenseSolution.linear(self.t, self.states)

    def states_at(self, t_grid: NDArray[np.float64]) -> NDArray[np.float64]:
        """The states (M, 5) at times ``t_grid`` (M,) [s] from the dense output.

        Beyond the last point the last state is held: a trajectory that ended early (it
        left the domain, ran out of propellant or could not trim) must count as wrong
        over the rest of the time span, not be left out of a comparison there.
        """
        return self.solution(t_grid)

    @property
    def altitude_m(self) -> NDArray[np.float64]:
        return self.states[:, IDX_R] - R_EARTH_M

    @property
    def velocity_mps(self) -> NDArray[np.float64]:
        return self.states[:, IDX_V]

    @property
    def gamma_deg(self) -> NDArray[np.float64]:
        return np.degrees(self.states[:, IDX_GAMMA])

    @property
    def mass_kg(self) -> NDArray[np.float64]:
        return self.states[:, IDX_MASS]

    @property
    def downrange_m(self) -> NDArray[np.float64]:
        return self.states[:, IDX_DOWNRANGE]

    @property
    def mach(self) -> NDArray[np.float64]:
        return self.z[:, IDX_MACH]

    @property
    def alpha_deg(self) -> NDArray[np.float64]:
        return self.z[:, IDX_ALPHA]

    @property
    def delta_deg(self) -> NDArray[np.float64]:
        return self.z[:, IDX_DELTA]

    @property
    def far(self) -> NDArray[np.float64]:
        return self.z[:, IDX_FAR]

    @property
    def propellant_kg(self) -> NDArray[np.float64]:
        return self.z[:, IDX_MPROP]


def integrate_trajectory(
    config: StudyConfig, provider: AeroProvider, atmosphere: Atmosphere = standard_atmosphere
) -> Trajectory:
    """Integrate the configured scenario on ``provider`` (see the module docstring).

    ``atmosphere`` (h [m] -> (T, p, rho, a)) is US 1976 unless given. Raises
    ``ValueError`` if the control law's far or the initial propellant lie outside
    the domain.
    """
    counting = CountingProvider(provider)
    dynamics = TrimmedDynamics(config, counting, atmosphere)
    guards, outcomes = _guards(dynamics)
    ic = config.integrator
    solution = integrate(
        dynamics.rhs,
        0.0,
        initial_state(config, dynamics.atmosphere),
        ic.t_final_s,
        rtol=ic.rtol,
        atol=ic.atol,
        max_step=ic.max_step_s,
        guards=guards,
        catch=STAGE_FAILURES,
        breakpoints=(*config.control.pitch_times_s, *config.control.far_times_s),
        boundary=(TrimError,),
        boundary_tol=TRIM_BOUNDARY_TOL_S,
    )
    z = np.array(
        [
            dynamics.aero_input(t, x, math.nan)[0] if aux is None else aux
            for t, x, aux in zip(solution.t, solution.y, solution.aux, strict=True)
        ]
    )
    status, message = _outcome(solution, outcomes, dynamics)
    return Trajectory(
        solution.t,
        solution.y,
        z,
        status,
        message,
        dynamics.rhs_evaluations,
        counting.calls,
        solution.dense,
    )


def _guards(dynamics: TrimmedDynamics) -> tuple[list[Guard], list[str]]:
    """Guard functions (>= 0 inside) and the status each one ends a trajectory with."""

    def margin(index: int, lo: float, hi: float) -> Guard:
        def guard(t: float, x: NDArray[np.float64]) -> float:
            value = dynamics.flight_condition(t, x)[index]
            return min(value - lo, hi - value)

        return guard

    guards = [
        margin(index, *bounds)
        for (index, _, _), bounds in zip(GUARDED, dynamics.bounds, strict=True)
    ]
    outcomes = [f"left_domain:{name}" for _, name, _ in GUARDED]
    dry = dynamics.dry_mass_kg

    def propellant(t: float, x: NDArray[np.float64]) -> float:
        return float(x[IDX_MASS]) - dry

    return [*guards, propellant], [*outcomes, "propellant_exhausted"]


def _outcome(solution: Solution, outcomes: list[str], dynamics: TrimmedDynamics) -> tuple[str, str]:
    """(status, one-line message) of a finished integration."""
    t_end = float(solution.t[-1])
    if solution.status == "finished":
        return "final_time", f"reached the final time t = {t_end:.6g} s"
    if isinstance(solution.error, AltitudeOutOfRange):
        return "left_domain:h", (
            f"a Runge-Kutta stage after t = {t_end:.6g} s left the atmosphere: {solution.error}"
        )
    if solution.status == "boundary":
        return "no_trim", (
            f"cannot trim beyond t = {t_end:.6g} s (located to {TRIM_BOUNDARY_TOL_S:g} s): "
            f"{solution.error}"
        )
    if solution.status == "failed":
        status = "no_trim" if isinstance(solution.error, TrimError) else "integrator_failed"
        return status, str(solution.error)
    assert solution.event is not None
    status = outcomes[solution.event]
    if status == "propellant_exhausted":
        return status, f"propellant exhausted at t = {t_end:.6g} s"
    index, name, unit = GUARDED[solution.event]
    value = dynamics.flight_condition(t_end, solution.y[-1])[index]
    lo, hi = dynamics.bounds[solution.event]
    return status, (
        f"{name} = {value:.6g}{unit} reached the domain bounds [{lo:g}, {hi:g}]{unit} "
        f"at t = {t_end:.6g} s"
    )
