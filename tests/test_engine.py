"""The representative model's engine: inlet compression, ignition, thermal choking
(docs/model.md, "Engine"), against closed forms where they exist."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from altraj.common.atmosphere import atmosphere
from altraj.common.domain import IDX_CD
from altraj.common.vehicle import VEHICLE
from altraj.worker.models import gasdynamics as gd
from altraj.worker.models.representative import (
    CP_AIR,
    FlowState,
    RepresentativeModel,
    choking_heat,
    combustor_and_nozzle,
    ignition_efficiency,
    inlet_compression,
)

MODEL = RepresentativeModel()


def test_inlet_without_internal_ramps_is_the_single_cowl_shock():
    """With no internal ramp the cowl shock turns the flow by the ramp angle: one oblique
    shock, the closed form of [NACA1135]."""
    v = replace(VEHICLE, inlet_ramp_angles_deg=())
    s1 = FlowState(4.0, 10_000.0, 400.0)
    out = inlet_compression(s1, v)
    shock = gd.oblique_shock(4.0, v.ramp_angle_rad)
    assert out.mach == pytest.approx(shock.mach, rel=1e-14)
    assert out.pressure == pytest.approx(10_000.0 * shock.pressure_ratio, rel=1e-14)
    assert out.temperature == pytest.approx(400.0 * shock.temperature_ratio, rel=1e-14)


def test_inlet_compression_conserves_total_temperature_and_loses_total_pressure():
    s1 = FlowState(4.0, 10_000.0, 400.0)
    out = inlet_compression(s1, VEHICLE)
    tt = 400.0 * gd.temperature_ratio_total(4.0)
    assert out.temperature * gd.temperature_ratio_total(out.mach) == pytest.approx(tt, rel=1e-12)
    pt_in = 10_000.0 * gd.pressure_ratio_total(4.0)
    assert out.pressure * gd.pressure_ratio_total(out.mach) < pt_in


@pytest.mark.parametrize(("mach", "h"), [(5.0, 22e3), (6.0, 25e3), (7.0, 28e3), (8.0, 30e3)])
def test_combustor_entry_in_published_cycle_ranges(mach, h):
    """Heiser & Pratt (1994, Ch. 5): cycle static temperature ratio psi = T3/T0 of a few
    to ~10, combustor entry Mach number a fraction ~0.2-0.4 of the flight Mach number;
    above the ~800 K hydrogen needs to burn from Mach 5 on."""
    state = MODEL.engine_state((h, mach, 3.0, 0.0, 0.015, 300.0))
    psi = state.entry_temperature_k / atmosphere(h).temperature_k
    assert 3.0 < psi < 10.0
    assert 0.2 < state.entry_mach / mach < 0.4
    assert state.entry_temperature_k > 800.0


def test_ignition_efficiency_is_the_logistic_of_the_entry_temperature():
    v = VEHICLE
    assert ignition_efficiency(v.ignition_temperature_k, v) == pytest.approx(
        0.5 * v.combustor_efficiency, rel=1e-15
    )
    for dt in (-80.0, -40.0, 40.0, 120.0):
        t = v.ignition_temperature_k + dt
        expected = v.combustor_efficiency / (1.0 + math.exp(-dt / v.ignition_width_k))
        assert ignition_efficiency(t, v) == pytest.approx(expected, rel=1e-13)
    assert ignition_efficiency(500.0, v) < 1e-3  # cold air does not burn
    assert ignition_efficiency(1500.0, v) == pytest.approx(v.combustor_efficiency, rel=1e-7)


def test_a_cold_inlet_releases_no_heat():
    """Mach 4 at 25 km: the combustor entry is far below ignition; fuel barely changes CD."""
    state = MODEL.engine_state((25e3, 4.0, 0.0, 0.0, 0.02, 300.0))
    assert state.entry_temperature_k < 700.0 and not state.started(VEHICLE)
    dry = MODEL.evaluate_point((25e3, 4.0, 0.0, 0.0, 0.0, 300.0))[IDX_CD]
    fuelled = MODEL.evaluate_point((25e3, 4.0, 0.0, 0.0, 0.02, 300.0))[IDX_CD]
    hot_dry = MODEL.evaluate_point((25e3, 7.0, 3.0, 0.0, 0.0, 300.0))[IDX_CD]
    hot_fuelled = MODEL.evaluate_point((25e3, 7.0, 3.0, 0.0, 0.02, 300.0))[IDX_CD]
    assert abs(fuelled - dry) < 0.1 * abs(hot_fuelled - hot_dry)


def test_single_segment_choking_heat_is_the_rayleigh_closed_form():
    """One constant-area segment chokes when Tt rises by the factor 1/(Tt/Tt*(M1))
    [NACA1135]: dTt_max = Tt1 (1/r(M1) - 1)."""
    v = replace(VEHICLE, combustor_segments=1)
    entry = FlowState(2.0, 100e3, 900.0)
    tt = 900.0 * gd.temperature_ratio_total(2.0)
    exact = tt * (1.0 / gd.rayleigh_total_temperature_ratio(2.0) - 1.0)
    assert choking_heat(entry, v, 10.0 * exact) == pytest.approx(exact, rel=1e-12)


def test_fuel_beyond_choking_is_not_burnt():
    """Past the choking far the heat released stays at the choking heat, the combustor exit
    is sonic-limited (peak Tt/Tt* = 1) and the nozzle exit no longer changes."""
    entry = FlowState(1.8, 200e3, 900.0)
    limit = choking_heat(entry, VEHICLE, 1e5)
    a, b = (combustor_and_nozzle(entry, far, VEHICLE) for far in (0.03, 0.04))
    assert a.choked and b.choked
    assert a.d_tt_burnt == pytest.approx(limit, rel=1e-12)
    assert b.d_tt_burnt == pytest.approx(limit, rel=1e-12)
    assert b.d_tt_wanted > a.d_tt_wanted > limit
    np.testing.assert_allclose(a.nozzle_exit, b.nozzle_exit, rtol=1e-10)
    below = combustor_and_nozzle(entry, 0.005, VEHICLE)
    assert not below.choked and below.d_tt_burnt == below.d_tt_wanted


def test_choking_far_is_where_the_engine_chokes_and_cd_has_its_kink():
    """The closed-form choking far separates started from choked, and CD(far) has a kink
    there (the regime boundary of docs/model.md): its slope drops sharply across it."""
    base = (22e3, 5.0, 3.0, 0.0, 0.0, 300.0)
    far_c = MODEL.engine_state(base).choking_far
    assert 0.005 < far_c < 0.04

    def at(far):
        return (*base[:4], far, base[5])

    assert not MODEL.engine_state(at(far_c * (1 - 1e-6))).choked
    assert MODEL.engine_state(at(far_c * (1 + 1e-6))).choked
    h = 1e-4 * far_c

    def cd(far):
        return MODEL.evaluate_point(at(far))[IDX_CD]

    left = (cd(far_c - h) - cd(far_c - 2 * h)) / h
    right = (cd(far_c + 2 * h) - cd(far_c + h)) / h
    assert left < 0.0  # below choking, fuel is thrust
    assert abs(right) < 0.2 * abs(left)  # beyond it, only the fuel's momentum is left


def test_heat_release_closed_form_below_choking():
    """dTt = eta far H / (cp (1 + far)) [MODEL.md] with eta the ignition efficiency."""
    entry = FlowState(2.0, 150e3, 1000.0)
    far = 0.008
    c = combustor_and_nozzle(entry, far, VEHICLE)
    eta = ignition_efficiency(1000.0, VEHICLE)
    expected = eta * far * VEHICLE.fuel_heating_value_j_kg / (CP_AIR * (1 + far))
    assert c.d_tt_wanted == pytest.approx(expected, rel=1e-14)
    assert c.d_tt_burnt == c.d_tt_wanted and c.wanted_tt_ratio < 1.0
