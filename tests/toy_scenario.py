"""A pinned toy scenario for the dynamics and trajectory tests.

Not the defaults (those are the example ascent and may be retuned): tight
tolerances, the early pitch program, a constant fuel-to-air ratio, and a small
vehicle that the analytic toy aero models of the tests can fly.
"""

from __future__ import annotations

from altraj.orchestrator.config import (
    ControlLaw,
    DomainConfig,
    IntegratorConfig,
    StudyConfig,
    VehicleConfig,
)

TOY_CONFIG = StudyConfig(
    integrator=IntegratorConfig(rtol=1e-6, atol=[1e-2, 1e-4, 1e-8, 1e-5, 1e-1]),
    control=ControlLaw(
        pitch_times_s=[0.0, 20.0, 60.0, 120.0],
        pitch_deg=[4.5, 4.0, 3.0, 2.5],
        far_times_s=[0.0],
        far=[0.025],
    ),
    vehicle=VehicleConfig(dry_mass_kg=2000.0, propellant_mass_kg=150.0, reference_area_m2=10.0),
    domain=DomainConfig(propellant_kg=(0.0, 150.0)),
)
