"""One vehicle definition (common/vehicle.py) for the dynamics and the exact model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from altraj.common.domain import IDX_DELTA
from altraj.common.vehicle import CONFIGURABLE, VEHICLE, Vehicle, VehicleMismatch
from altraj.orchestrator.cli import main
from altraj.orchestrator.config import ConfigError, parse_config
from altraj.orchestrator.reference import compute_reference
from altraj.worker.adapters.options import AdapterConfigError
from altraj.worker.adapters.registry import load_adapter

Z = np.array([25_000.0, 6.0, 3.0, 1.0, 0.015, 300.0])


def test_configurable_fields_are_vehicle_fields_and_the_config_defaults_are_the_vehicle():
    assert set(CONFIGURABLE) <= {f.name for f in dataclasses.fields(Vehicle)}
    assert parse_config({}).vehicle.to_vehicle() == VEHICLE


def test_a_heavier_dry_mass_changes_the_trimmed_elevator_of_the_reference():
    """The exact model's c.g. follows the scenario's masses: 9,000 kg dry moves it aft
    (the dry c.g. is ahead of the tank), so the trim at t = 0 changes."""
    light = compute_reference(parse_config({}))
    heavy = compute_reference(parse_config({"vehicle": {"dry_mass_kg": 9000.0}}))
    d0, d1 = light.trajectory.z[0, IDX_DELTA], heavy.trajectory.z[0, IDX_DELTA]
    assert abs(d1 - d0) > 1e-3
    cg_light = VEHICLE.cg_m(700.0)[0]
    cg_heavy = dataclasses.replace(VEHICLE, dry_mass_kg=9000.0).cg_m(700.0)[0]
    assert cg_heavy != cg_light


def test_a_bigger_tank_runs_and_the_domain_follows_it(capsys):
    config = parse_config({"vehicle": {"propellant_mass_kg": 1000.0}})
    assert config.domain.propellant_kg == (0.0, 1000.0)
    assert config.initial_propellant_kg == 1000.0
    ref = compute_reference(config)
    assert ref.status == "final_time" and ref.trajectory.z[0, 5] == 1000.0


@pytest.mark.parametrize(
    "vehicle",
    [{"dry_mass_kg": -1.0}, {"propellant_mass_kg": 0.0}, {"reference_area_m2": "x"}, {"span": 2}],
)
def test_bad_vehicle_values_are_one_line(vehicle):
    with pytest.raises(ConfigError) as info:
        parse_config({"vehicle": vehicle})
    assert "\n" not in str(info.value) and "vehicle" in str(info.value)


def test_a_domain_wider_than_the_tank_fails_in_one_line(tmp_path, capsys):
    path = tmp_path / "wide.toml"
    path.write_text("[domain]\npropellant_kg = [0.0, 1000.0]\n[initial]\npropellant_kg = 900.0\n")
    assert main(["reference", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "tank" in err


def test_the_representative_adapter_adopts_the_studys_vehicle():
    adapter = load_adapter("representative", {})
    before = adapter.evaluate(Z, job_id="j", attempt=1)
    adapter.use_vehicle({**VEHICLE.configurable(), "dry_mass_kg": 9000.0})
    after = adapter.evaluate(Z, job_id="j", attempt=1)
    assert adapter.model.vehicle.dry_mass_kg == 9000.0
    assert after[2] != before[2] and after[0] == before[0]  # Cm moves with the c.g.


def test_a_pinned_adapter_refuses_another_vehicle_in_one_line():
    adapter = load_adapter("representative", {"vehicle": {"dry_mass_kg": 7000.0}})
    adapter.use_vehicle(VEHICLE.configurable())  # the same vehicle: accepted
    with pytest.raises(VehicleMismatch) as info:
        adapter.use_vehicle({**VEHICLE.configurable(), "tank_x_fraction": 0.5})
    assert str(info.value) == (
        "this worker's vehicle is not the study's: tank_x_fraction is 0.42 here but 0.5 "
        "in the study"
    )
    with pytest.raises(VehicleMismatch):
        adapter.use_vehicle({"dry_mass_kg": 7000.0})  # incomplete


def test_bad_pinned_vehicles_are_adapter_config_errors():
    with pytest.raises(AdapterConfigError) as info:
        load_adapter("representative", {"vehicle": {"wingspan": 3.0}})
    assert "unknown field" in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(AdapterConfigError):
        load_adapter("representative", {"vehicle": {"dry_mass_kg": -5.0}})
