"""US Standard Atmosphere 1976, 0-71 km geometric altitude (the first seven layers).

Source: U.S. Standard Atmosphere, 1976 (NOAA-S/T 76-1562): layer table, hydrostatics.
Temperature is piecewise linear in geopotential altitude H = r0 z / (r0 + z); the
pressure follows from hydrostatic equilibrium in each layer:

* lapse rate L != 0:  p = p_b (T_b / T)^(g0 / (R L)),  T = T_b + L (H - H_b);
* isothermal layer:   p = p_b exp(-g0 (H - H_b) / (R T_b)).

Two paths share the same layer table: :func:`atmosphere` (one altitude, pure-Python
``math``, a few microseconds: it sits in every right-hand side of the dynamics) and
:func:`atmosphere_array` (numpy, for arrays of altitudes).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

GAMMA = 1.4  # ratio of specific heats of air [-] (US76)
R_AIR = 287.05287  # specific gas constant of air [J/(kg K)] (US76: R* / M0)
G0 = 9.80665  # standard gravity [m/s^2] (US76)
R0 = 6_356_766.0  # effective Earth radius for geopotential altitude [m] (US76)

# Layer bases: geopotential altitude [m], temperature [K], lapse rate [K/m], pressure [Pa]
# (US76 layer table; base pressures from the hydrostatic integration of the layers below).
LAYER_H_M: tuple[float, ...] = (0.0, 11_000.0, 20_000.0, 32_000.0, 47_000.0, 51_000.0, 71_000.0)
LAYER_T_K: tuple[float, ...] = (288.15, 216.65, 216.65, 228.65, 270.65, 270.65, 214.65)
LAYER_LAPSE_K_M: tuple[float, ...] = (-0.0065, 0.0, 0.001, 0.0028, 0.0, -0.0028, -0.002)
LAYER_P_PA: tuple[float, ...] = (
    101_325.0,
    22_632.06,
    5_474.889,
    868.0187,
    110.9063,
    66.93887,
    3.956420,
)
MAX_ALTITUDE_M = 71_000.0 * R0 / (R0 - 71_000.0)  # top of the 7th layer, geometric [m]


class AtmosphereState(NamedTuple):
    """Static state of the air: temperature [K], pressure [Pa], density [kg/m^3],
    speed of sound [m/s]."""

    temperature_k: float
    pressure_pa: float
    density_kg_m3: float
    speed_of_sound_m_s: float


def geopotential_altitude(z_m: float) -> float:
    """Geopotential altitude H [m] of the geometric altitude z [m] (US76)."""
    return R0 * z_m / (R0 + z_m)


class AltitudeOutOfRange(ValueError):
    """An altitude outside the tabulated atmosphere [0, MAX_ALTITUDE_M] m (or NaN).

    The trajectory integrator treats it like an untrimmable stage: a boundary inside
    the step, which it shrinks (a wild surrogate can throw one Runge-Kutta stage far
    outside the flight corridor while the accepted states stay inside it)."""


def _check_range(z_min: float, z_max: float) -> None:
    if not (z_min >= 0.0 and z_max <= MAX_ALTITUDE_M):  # NaN fails too
        raise AltitudeOutOfRange(
            f"altitude outside the tabulated atmosphere [0, {MAX_ALTITUDE_M:.0f}] m: "
            f"[{z_min}, {z_max}]"
        )


def atmosphere(z_m: float) -> AtmosphereState:
    """US76 state at one geometric altitude z [m] (0 <= z <= ~71.8 km); scalar fast path."""
    _check_range(z_m, z_m)
    H = R0 * z_m / (R0 + z_m)
    i = bisect_right(LAYER_H_M, H) - 1
    Tb, L, pb = LAYER_T_K[i], LAYER_LAPSE_K_M[i], LAYER_P_PA[i]
    dH = H - LAYER_H_M[i]
    if L == 0.0:
        T = Tb
        p = pb * math.exp(-G0 * dH / (R_AIR * Tb))
    else:
        T = Tb + L * dH
        p = pb * (Tb / T) ** (G0 / (R_AIR * L))
    return AtmosphereState(T, p, p / (R_AIR * T), math.sqrt(GAMMA * R_AIR * T))


def atmosphere_array(
    z_m: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """US76 state on an array of geometric altitudes z [m]; vectorised path.

    Returns (temperature [K], pressure [Pa], density [kg/m^3], speed of sound [m/s]),
    each with the shape of ``z_m``.
    """
    z = np.asarray(z_m, dtype=float)
    if z.size:
        _check_range(float(np.min(z)), float(np.max(z)))
    H = R0 * z / (R0 + z)
    i = np.searchsorted(np.asarray(LAYER_H_M), H, side="right") - 1
    Tb = np.asarray(LAYER_T_K)[i]
    L = np.asarray(LAYER_LAPSE_K_M)[i]
    pb = np.asarray(LAYER_P_PA)[i]
    dH = H - np.asarray(LAYER_H_M)[i]
    T = Tb + L * dH
    isothermal = L == 0.0
    safe_L = np.where(isothermal, 1.0, L)
    p = np.where(
        isothermal,
        pb * np.exp(-G0 * dH / (R_AIR * Tb)),
        pb * (Tb / T) ** (G0 / (R_AIR * safe_L)),
    )
    return T, p, p / (R_AIR * T), np.sqrt(GAMMA * R_AIR * T)
