"""The vehicle: one definition that the dynamics (orchestrator) and the representative
aero-propulsive model (worker) both use, every constant in one place with unit and source.

A study's ``[vehicle]`` section overrides the fields in :data:`CONFIGURABLE`
(:meth:`Vehicle.with_overrides`); the orchestrator publishes them in the study status and
a worker whose adapter models another vehicle refuses to work for the study
(docs/protocol.md, "The study's vehicle").

The outline is that of Bolender & Doman, "Nonlinear longitudinal dynamical model of an
air-breathing hypersonic vehicle", J. Spacecraft Rockets 44(2), 2007 [BD07] (a 100 ft
vehicle: forebody 47 ft, engine 20 ft, aftbody 33 ft, upper surface 3 deg, lower ramp
6.2 deg, inlet height 3.5 ft), scaled to a demonstrator of ``length_m``. Mass, span,
centre of gravity, nozzle, combustor divergence and elevator are ours ("tuned"):
chosen so that the scenarios of docs/model.md (Mach 5-9.4 at 21-33 km, q ~ 40-85 kPa)
trim with alpha of a few degrees and |delta| well inside +-20 deg, and accelerate at
a fuel flow below the thermal-choking limit. The inlet is taller than [BD07]'s (5 % of
the length instead of 3.5 %) for thrust margin.

Body frame used throughout the representative model: origin at the nose, x aft along
the engine axis, z up, in metres.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from altraj.common.errors import UserError


@dataclass(frozen=True)
class Vehicle:
    """Geometry, mass properties, engine and fuel constants of the demonstrator."""

    # --- outline [BD07 proportions, scaled]
    length_m: float = 10.0  # nose to tail [m] (tuned scale: demonstrator size)
    span_m: float = 2.5  # width of the 2-D body; the engine spans it [m] (tuned)
    forebody_fraction: float = 0.47  # forebody length / length [-] [BD07: 47/100]
    engine_fraction: float = 0.20  # engine length / length [-] [BD07: 20/100]
    upper_angle_deg: float = 3.0  # upper surface to body x axis [deg] [BD07: 3]
    ramp_angle_deg: float = 6.0  # lower forebody ramp to body x axis [deg] [BD07: 6.2]
    inlet_height_fraction: float = 0.05  # inlet height / length [-] (tuned; [BD07]: 3.5/100)

    # --- reference quantities of the coefficients
    reference_area_m2: float = 25.0  # S = length x span, planform of the 2-D body [m^2]
    mean_chord_m: float = 10.0  # c = length, the moment reference length [m]

    # --- mass properties (tuned)
    dry_mass_kg: float = 7000.0  # structure, systems, payload [kg]
    propellant_mass_kg: float = 700.0  # hydrogen capacity, full tank [kg]: ~120 s at far 0.025
    dry_cg_x_fraction: float = 0.40  # dry c.g. / length [-]; nose ballast as on the X-43A
    dry_cg_z_m: float = 0.0  # dry c.g. height above the nose [m]
    tank_x_fraction: float = 0.42  # propellant centroid / length [-]
    tank_z_m: float = 0.0  # propellant centroid height above the nose [m]

    # --- engine (docs/model.md, "Engine")
    # Mixed-compression inlet: behind the forebody shock, internal ramps each turn the
    # flow further by these angles, then the cowl shock turns it back to the engine axis
    # (Smart, "Scramjet inlets", RTO-EN-AVT-185, 2010: multi-shock 2-D inlets). Chosen
    # (tuned) for a combustor-entry T3/T0 of ~3.4-9 and M3/M0 of ~0.25-0.35 over Mach
    # 4.5-10, the range of Heiser & Pratt, "Hypersonic Airbreathing Propulsion", AIAA
    # 1994, Ch. 5 (cycle static temperature ratio psi = T3/T0).
    inlet_ramp_angles_deg: tuple[float, ...] = (6.0, 6.0, 6.0)
    combustor_area_ratio: float = 3.0  # combustor exit / entry area [-] (tuned)
    combustor_segments: int = 6  # Rayleigh segments discretising the divergent combustor
    nozzle_area_ratio: float = 3.0  # internal nozzle exit / combustor exit area [-] (tuned)
    combustor_efficiency: float = 0.9  # heat released / heating value, burning fully [-]
    # Ignition: the burnt fraction rises as a logistic of the combustor-entry static
    # temperature, half at ignition_temperature_k. Hydrogen-air self-ignites within a
    # scramjet's ~1 ms residence time at roughly 850-1000 K (Huber, Schexnayder &
    # McClinton, NASA TP-1457, 1979; Segal, "The Scramjet Engine", CUP 2009, Ch. 5);
    # the half point slightly below that range stands for cavity flameholding (assumed).
    ignition_temperature_k: float = 800.0  # combustor-entry T of half the full burn [K]
    ignition_width_k: float = 40.0  # logistic width: 12 % -> 88 % over +-2 widths [K]
    stoichiometric_far: float = 0.0292  # H2-air stoichiometric fuel-to-air ratio [-]
    fuel_heating_value_j_kg: float = 120.0e6  # lower heating value of H2 [J/kg]
    wall_temperature_k: float = 1000.0  # radiation-cooled skin temperature [K] (assumed)

    # --- elevator: all-moving horizontal tails at the sides of the aftbody, in the
    # free stream (outside the plume); flat plates, positive delta trailing edge down
    elevator_area_m2: float = 5.0  # planform of both tails [m^2] (tuned)
    elevator_chord_m: float = 1.0  # streamwise chord [m] (for skin friction)
    elevator_x_fraction: float = 0.95  # hinge (centre of pressure) / length [-]
    elevator_z_m: float = 0.0  # hinge height above the nose [m]

    @property
    def forebody_length_m(self) -> float:
        """Nose to inlet [m]."""
        return self.forebody_fraction * self.length_m

    @property
    def engine_length_m(self) -> float:
        """Inlet face to nozzle exit [m]."""
        return self.engine_fraction * self.length_m

    @property
    def inlet_height_m(self) -> float:
        """Inlet (and combustor) height [m]."""
        return self.inlet_height_fraction * self.length_m

    @property
    def inlet_ramp_angles_rad(self) -> tuple[float, ...]:
        return tuple(math.radians(a) for a in self.inlet_ramp_angles_deg)

    @property
    def upper_angle_rad(self) -> float:
        return math.radians(self.upper_angle_deg)

    @property
    def ramp_angle_rad(self) -> float:
        return math.radians(self.ramp_angle_deg)

    def cg_m(self, propellant_kg: float) -> tuple[float, float]:
        """Centre of gravity (x aft of the nose, z up) [m] with ``propellant_kg`` on board:
        the mass-weighted mean of the dry c.g. and the tank centroid."""
        m = self.dry_mass_kg + propellant_kg
        x = (self.dry_mass_kg * self.dry_cg_x_fraction + propellant_kg * self.tank_x_fraction) / m
        z = (self.dry_mass_kg * self.dry_cg_z_m + propellant_kg * self.tank_z_m) / m
        return x * self.length_m, z

    def with_overrides(self, overrides: dict[str, Any]) -> Vehicle:
        """This vehicle with the :data:`CONFIGURABLE` fields of ``overrides`` replaced;
        ValueError (one line) for an unknown field or a non-positive mass or size."""
        unknown = sorted(set(overrides) - set(CONFIGURABLE))
        if unknown:
            raise ValueError(f"vehicle: unknown field(s) {unknown}; known: {list(CONFIGURABLE)}")
        values = {k: float(v) for k, v in overrides.items()}
        bad = [k for k in POSITIVE if k in values and not values[k] > 0.0]
        if bad:
            raise ValueError(f"vehicle: {bad[0]} must be > 0, got {values[bad[0]]}")
        return replace(self, **values)

    def configurable(self) -> dict[str, float]:
        """The :data:`CONFIGURABLE` fields and their values (what a study publishes)."""
        return {k: float(v) for k, v in asdict(self).items() if k in CONFIGURABLE}


CONFIGURABLE: tuple[str, ...] = (
    "dry_mass_kg",
    "propellant_mass_kg",
    "reference_area_m2",
    "mean_chord_m",
    "dry_cg_x_fraction",
    "tank_x_fraction",
)
"""Fields a study's ``[vehicle]`` may set: masses, tank, reference quantities, c.g. law."""
POSITIVE: tuple[str, ...] = CONFIGURABLE[:4]

VEHICLE = Vehicle()


class VehicleMismatch(UserError):
    """A worker's exact code models another vehicle than the study's (one line)."""


def vehicle_difference(mine: dict[str, float], study: dict[str, Any]) -> str | None:
    """None if the study's published vehicle (:meth:`Vehicle.configurable`) is ``mine``,
    else one line naming the first field that differs (relative tolerance 1e-9)."""
    for name in CONFIGURABLE:
        theirs = study.get(name)
        if not isinstance(theirs, int | float) or isinstance(theirs, bool):
            return f"the study's vehicle has no valid {name} (got {theirs!r})"
        if not math.isclose(mine[name], float(theirs), rel_tol=1e-9, abs_tol=0.0):
            return f"{name} is {mine[name]:g} here but {float(theirs):g} in the study"
    return None
