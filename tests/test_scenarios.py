"""The shipped benchmark scenarios (orchestrator/scenarios/) and their selection."""

from __future__ import annotations

import json

import numpy as np
import pytest

from altraj.common.domain import IDX_ALPHA, IDX_DELTA, IDX_H, IDX_MACH, IDX_MPROP
from altraj.orchestrator.cli import main
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.reference import compute_reference, exact_model
from altraj.orchestrator.scenarios import list_scenarios, load_scenario, scenario_names

SHIPPED = scenario_names()


def test_the_four_scenarios_are_shipped_and_listed(capsys):
    assert {"example-ascent", "long-ascent", "climb-cruise", "long-ascent-offset-prior"} <= set(
        SHIPPED
    )
    assert main(["scenarios", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["scenarios"]
    assert [e["name"] for e in listed] == SHIPPED
    assert all(e["description"] and e["duration_s"] > 0 for e in listed)
    assert main(["scenarios"]) == 0
    assert "long-ascent" in capsys.readouterr().out


def test_the_example_ascent_is_the_default():
    example = load_scenario("example-ascent")
    default = StudyConfig()
    assert example.model_dump(exclude={"scenario"}) == default.model_dump(exclude={"scenario"})
    assert [e.name for e in list_scenarios()] == SHIPPED


def test_long_ascent_is_paper_scale():
    config = load_scenario("long-ascent")
    assert config.integrator.t_final_s >= 300
    assert len(set(config.control.far)) >= 3  # at least two throttle changes
    pitch = np.diff(config.control.pitch_deg)
    assert (pitch > 0).any() and (pitch < 0).any()  # a pull-up and a push-over


def test_scenario_option_selects_and_unknown_names_are_one_line(capsys, tmp_path):
    assert main(["reference", "--scenario", "climb-cruise", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["t_final"] == pytest.approx(load_scenario("climb-cruise").integrator.t_final_s)
    assert main(["reference", "--scenario", "no-such"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "unknown scenario 'no-such'" in err and "long-ascent" in err
    assert main(["study", "--scenario", "x", "--resume", "--out", str(tmp_path / "s.h5")]) == 2


@pytest.mark.parametrize("name", SHIPPED)
def test_each_scenario_flies_trimmed_inside_the_domain_with_the_engine_started(name):
    """The exact reference reaches the final time (a failed trim or a domain exit would end
    it early), every point lies inside the domain with the elevator well inside its range,
    and at every step the engine burns and is not thermally choked (docs/model.md)."""
    config = load_scenario(name)
    ref = compute_reference(config)
    model = exact_model(config)
    for t, z in zip(ref.trajectory.t, ref.trajectory.z, strict=True):
        state = model.engine_state(z)
        assert state.started(model.vehicle), f"{name}: engine not started at t = {t:.1f} s"
        assert 700.0 < state.entry_temperature_k < 2300.0 and 1.5 < state.entry_mach < 2.6
    assert ref.status == "final_time"
    assert ref.trajectory.t[-1] == pytest.approx(config.integrator.t_final_s)
    z = ref.trajectory.z
    config.domain.to_domain().check(z)
    lo, hi = config.domain.delta_deg
    assert (np.abs(z[:, IDX_DELTA]) < 0.75 * max(abs(lo), abs(hi))).all()
    assert (z[:, IDX_MPROP] > 0).all()
    assert np.ptp(z[:, IDX_H]) > 5_000 and np.ptp(z[:, IDX_MACH]) > 2
    assert (np.abs(z[:, IDX_ALPHA]) < 8).all()


def test_long_ascent_reference_needs_paper_scale_calls(capsys):
    assert main(["reference", "--scenario", "long-ascent", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["exact_calls"] >= 1500 and out["status"] == "final_time"


def _outside_prior(name: str) -> float:
    """Fraction of the reference's steps where h or Mach is outside the prior corridor."""
    config = load_scenario(name)
    ref = compute_reference(config)
    t, z, prior = ref.trajectory.t, ref.trajectory.z, config.prior
    dh = np.abs(z[:, IDX_H] - np.interp(t, prior.times_s, prior.altitude_m))
    dm = np.abs(z[:, IDX_MACH] - np.interp(t, prior.times_s, prior.mach))
    return float(((dh > prior.half_width_altitude_m) | (dm > prior.half_width_mach)).mean())


def test_the_offset_prior_misses_the_trajectory_the_long_ascent_prior_contains():
    assert _outside_prior("long-ascent") == 0.0
    assert _outside_prior("long-ascent-offset-prior") > 0.9
    offset, base = load_scenario("long-ascent-offset-prior"), load_scenario("long-ascent")
    same = ("vehicle", "initial", "control", "integrator", "domain")
    assert offset.model_dump(include=set(same)) == base.model_dump(include=set(same))
