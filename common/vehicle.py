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
centre of gravity, nozzle and elevator are ours ("tuned"): chosen so that the example
ascent of MODEL.md (Mach 5 at 22 km to Mach 8 at 30 km, q ~ 50-70 kPa) trims with
alpha of a few degrees, |delta| well inside +-20 deg, and a net thrust that accelerates
the vehicle by 10-15 m/s^2 at far = 0.025. The inlet is taller than [BD07]'s (5 % of
the length instead of 3.5 %) for that thrust margin.

Body frame used throughout the representative model: origin at the nose, x aft along
the engine axis, z up, in metres.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any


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

    # --- engine
    combustor_area_ratio: float = 2.0  # combustor exit / entry area [-] (tuned)
    combustor_segments: int = 4  # Rayleigh segments discretising the divergent combustor
    nozzle_area_ratio: float = 3.0  # internal nozzle exit / combustor exit area [-] (tuned)
    combustor_efficiency: float = 0.9  # fraction of the fuel's heating value released [-]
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
