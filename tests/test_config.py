"""Config loading: defaults, TOML, and one-line errors naming the field."""

from __future__ import annotations

import pytest

from altraj.orchestrator.config import ConfigError, StudyConfig, load_config, parse_config


def test_defaults_are_the_example_ascent():
    config = load_config(None)
    assert config == StudyConfig()
    assert config.initial.mach < 6 and config.integrator.t_final_s > 0
    assert config.initial_propellant_kg == config.vehicle.propellant_mass_kg


def test_toml_overrides(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[integrator]\nrtol = 1e-7\n[infill]\nstrategy = 'random'\n")
    config = load_config(path)
    assert config.integrator.rtol == 1e-7 and config.infill.strategy == "random"


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"integrator": {"rtol": -1}}, "integrator.rtol"),
        ({"infill": {"strategy": "best"}}, "infill.strategy"),
        ({"control": {"pitch_deg": [1.0]}}, "control"),
        ({"domain": {"mach": [8, 4]}}, "domain"),
        ({"stop": {"budget": "many"}}, "stop.budget"),
        ({"vehicle": {"colour": "red"}}, "vehicle.colour"),
        ({"control": {"pitch_times_s": [0, 5, 5, 9]}}, "control"),
    ],
)
def test_bad_value_names_the_field_in_one_line(data, field):
    with pytest.raises(ConfigError) as info:
        parse_config(data, "f.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"f.toml: {field}")


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[integrator\nrtol = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_cross_section_checks_name_the_field():
    with pytest.raises(ConfigError, match=r"control\.far"):
        parse_config({"control": {"far_times_s": [0.0], "far": [0.09]}})
    with pytest.raises(ConfigError, match=r"initial\.propellant_kg"):
        parse_config({"initial": {"propellant_kg": 1e9}})


def test_a_budget_below_the_initial_doe_is_refused():
    with pytest.raises(ConfigError, match=r"stop\.budget: 5 exact calls cannot cover"):
        parse_config({"stop": {"budget": 5}})
    assert parse_config({"stop": {"budget": 5}, "infill": {"strategy": "none"}}).stop.budget == 5
