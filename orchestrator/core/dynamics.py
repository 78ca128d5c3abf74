"""Trimmed 3-DOF point-mass dynamics over a spherical, non-rotating Earth.

State x = (r [m], v [m/s], gamma [rad], m [kg], downrange [m]); the paper's
equations (Sec. 2.1) with thrust inside the net coefficients (DESIGN.md):

    r'         = v sin(gamma)
    v'         = -D / m - g sin(gamma)
    gamma'     = L / (m v) - g cos(gamma) / v + v cos(gamma) / r
    m'         = -far * mdot_air
    downrange' = R_E v cos(gamma) / r        (arc length of the ground track)

with D = q S CD, L = q S CL, q = rho v^2 / 2, g = mu / r^2 (Vinh, Busemann &
Culp, "Hypersonic and Planetary Entry Flight Mechanics", 1980, Ch. 2, with the
Earth's rotation dropped).

The aero input is z = (h = r - R_E, M = v / a(h), alpha = theta_cmd(t) - gamma
[deg], delta trimmed so that Cm = 0, far(t), m_prop = m - dry mass). z is clamped
onto the domain box before the provider sees it. Along an accepted trajectory this
changes nothing (the trajectory ends where it leaves the domain); it only affects
the Runge-Kutta stages of the one step that overshoots the boundary, which are
then evaluated on the boundary instead of outside it: the exact model is never
asked outside its domain, and exact and surrogate trajectories are treated alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from altraj.common.atmosphere import atmosphere as standard_atmosphere
from altraj.common.domain import IDX_CD, IDX_CL, IDX_FAR, IDX_MDOT
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.aero import AeroProvider
from altraj.orchestrator.core.control import Guidance
from altraj.orchestrator.core.trim import ElevatorTrim, TrimState

R_EARTH_M = 6_371_000.0
"""Mean Earth radius [m] (IUGG mean radius R1, rounded to the metre)."""
MU_EARTH_M3_S2 = 3.986004418e14
"""Earth's gravitational parameter [m^3/s^2] (WGS 84 / IERS Conventions 2010)."""

N_STATE = 5
IDX_R, IDX_V, IDX_GAMMA, IDX_MASS, IDX_DOWNRANGE = range(N_STATE)
STATE_NAMES: tuple[str, ...] = ("r", "v", "gamma", "m", "downrange")
STATE_UNITS: tuple[str, ...] = ("m", "m/s", "rad", "kg", "m")

Value = TypeVar("Value", float, NDArray[np.float64])
"""A float (one right-hand side) or an array of them (many rows)."""

Atmosphere = Callable[[float], tuple[float, float, float, float]]
"""h [m] -> (T [K], p [Pa], rho [kg/m^3], a [m/s]); by default the scalar US 1976
standard atmosphere of :mod:`altraj.common.atmosphere`."""


def initial_state(
    config: StudyConfig, atmosphere: Atmosphere = standard_atmosphere
) -> NDArray[np.float64]:
    """x(0) (5,) from the config's initial altitude, Mach, flight-path angle and propellant."""
    init = config.initial
    a = atmosphere(init.altitude_m)[3]
    return np.array(
        [
            R_EARTH_M + init.altitude_m,
            init.mach * a,
            math.radians(init.gamma_deg),
            config.vehicle.dry_mass_kg + config.initial_propellant_kg,
            init.downrange_m,
        ]
    )


class TrimmedDynamics:
    """x' = f(t, x) with the elevator trimmed at every evaluation.

    ``rhs(t, x)`` returns (x' (5,), z (6,)), z being the aero input actually used.
    ``rhs_evaluations`` counts the calls; ``trim_state`` carries the trim's warm
    start from one call to the next. Count aero calls by passing a
    :class:`~altraj.orchestrator.core.aero.CountingProvider`.
    """

    def __init__(
        self,
        config: StudyConfig,
        provider: AeroProvider,
        atmosphere: Atmosphere = standard_atmosphere,
    ) -> None:
        self.provider = provider
        self.atmosphere = atmosphere
        self.guidance = Guidance.from_config(config.control)
        domain = config.domain
        self.trim = ElevatorTrim(provider, domain.delta_deg, config.integrator.trim_tol_deg)
        self.trim_state = TrimState()
        self.dry_mass_kg = config.vehicle.dry_mass_kg
        self.area_m2 = config.vehicle.reference_area_m2
        self.bounds = (domain.altitude_m, domain.mach, domain.alpha_deg)
        self.far_bounds, self.propellant_bounds = domain.far, domain.propellant_kg
        self.rhs_evaluations = 0  # far(t) and the initial propellant: checked by StudyConfig

    def flight_condition(self, t: float, x: NDArray[np.float64]) -> tuple[float, ...]:
        """(h [m], M [-], alpha [deg], far [-], m_prop [kg]) at t [s], state x; not clamped."""
        return self._condition(t, *x[:IDX_DOWNRANGE].tolist())[:5]

    def _condition(self, t: float, r: float, v: float, gamma: float, m: float) -> tuple[float, ...]:
        """(h, M, alpha, far, m_prop, rho [kg/m^3]) from the state's scalars."""
        h = r - R_EARTH_M
        _, _, rho, a = self.atmosphere(h)
        alpha = self.guidance.pitch_deg(t) - math.degrees(gamma)
        return h, v / a, alpha, self.guidance.far(t), m - self.dry_mass_kg, rho

    def aero_input(self, t: float, x: NDArray[np.float64], delta_deg: float) -> NDArray[np.float64]:
        """z (1, 6) clamped onto the domain, at t [s], state x and the given delta [deg]."""
        h, mach, alpha, far, m_prop, _ = self._condition(t, *x[:IDX_DOWNRANGE].tolist())
        return self._clamped(h, mach, alpha, delta_deg, far, m_prop)

    def _clamped(
        self, h: float, mach: float, alpha: float, delta: float, far: float, m_prop: float
    ) -> NDArray[np.float64]:
        (h_lo, h_hi), (m_lo, m_hi), (a_lo, a_hi) = self.bounds
        p_lo, p_hi = self.propellant_bounds
        return np.array(
            [
                [
                    min(max(h, h_lo), h_hi),
                    min(max(mach, m_lo), m_hi),
                    min(max(alpha, a_lo), a_hi),
                    delta,
                    far,
                    min(max(m_prop, p_lo), p_hi),
                ]
            ]
        )

    def rhs(
        self, t: float, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(x' (5,), z (6,)) at time t [s] and state x (5,). Raises
        :class:`~altraj.orchestrator.core.trim.TrimError` if Cm = 0 has no root in range."""
        self.rhs_evaluations += 1
        r, v, gamma, m, _ = x.tolist()
        h, mach, alpha, far, m_prop, rho = self._condition(t, r, v, gamma, m)
        guess = self.trim_state.delta_deg
        z = self._clamped(h, mach, alpha, 0.0 if guess is None else guess, far, m_prop)
        cd, cl, _, mdot_air = self.trim.solve(t, z, self.trim_state).tolist()
        sin_g, cos_g = math.sin(gamma), math.cos(gamma)
        rates = _rates(r, v, sin_g, cos_g, m, far, rho, self.area_m2, cd, cl, mdot_air)
        return np.array(rates), z[0]

    def aero_inputs_rows(
        self, t: NDArray[np.float64], x: NDArray[np.float64], delta_deg: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(z (k, 6) clamped onto the domain, rho (k,) [kg/m^3]) at times t (k,) [s],
        states x (k, 5) and elevator settings delta_deg (k,) [deg]: :meth:`aero_input`
        for many rows (the atmosphere is called once per distinct altitude)."""
        h = x[:, IDX_R] - R_EARTH_M
        levels, where = np.unique(h, return_inverse=True)
        atm = np.array([self.atmosphere(level)[2:] for level in levels.tolist()])[where]
        rho, a = atm[:, 0], atm[:, 1]
        z = np.column_stack(
            [
                h,
                x[:, IDX_V] / a,
                self.guidance.pitch_deg.evaluate(t) - np.degrees(x[:, IDX_GAMMA]),
                delta_deg,
                self.guidance.far.evaluate(t),
                x[:, IDX_MASS] - self.dry_mass_kg,
            ]
        )
        (h_lo, h_hi), (m_lo, m_hi), (a_lo, a_hi) = self.bounds
        p_lo, p_hi = self.propellant_bounds
        lower = np.array([h_lo, m_lo, a_lo, -np.inf, -np.inf, p_lo])
        upper = np.array([h_hi, m_hi, a_hi, np.inf, np.inf, p_hi])
        return np.clip(z, lower, upper), rho

    def rates_rows(
        self,
        x: NDArray[np.float64],
        z: NDArray[np.float64],
        y: NDArray[np.float64],
        rho: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """x' (k, 5) at states x (k, 5) with aero inputs z (k, 6) (for far), outputs
        y (k, 4) and densities rho (k,): the right-hand side with the outputs given
        (no trim), the same equations as :meth:`rhs`."""
        gamma = x[:, IDX_GAMMA]
        rates = _rates(
            x[:, IDX_R],
            x[:, IDX_V],
            np.sin(gamma),
            np.cos(gamma),
            x[:, IDX_MASS],
            z[:, IDX_FAR],
            rho,
            self.area_m2,
            y[:, IDX_CD],
            y[:, IDX_CL],
            y[:, IDX_MDOT],
        )
        return np.column_stack(rates)


def _rates(
    r: Value,
    v: Value,
    sin_g: Value,
    cos_g: Value,
    m: Value,
    far: Value,
    rho: Value,
    area: float,
    cd: Value,
    cl: Value,
    mdot_air: Value,
) -> tuple[Value, ...]:
    """The five state rates (module docstring) from floats or equally shaped arrays
    (arithmetic only, so that the scalar and the row-wise paths share one formula)."""
    qs = 0.5 * rho * v * v * area
    g = MU_EARTH_M3_S2 / (r * r)
    return (
        v * sin_g,
        -qs * cd / m - g * sin_g,
        qs * cl / (m * v) - g * cos_g / v + v * cos_g / r,
        -far * mdot_air,
        R_EARTH_M * v * cos_g / r,
    )
