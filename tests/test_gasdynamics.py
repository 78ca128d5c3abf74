"""Oblique shock, Prandtl-Meyer, isentropic and Rayleigh relations of the model."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from altraj.worker.models import gasdynamics as gd

machs = st.floats(1.2, 25.0)


@given(mach=machs, frac=st.floats(1e-4, 0.999))
@settings(max_examples=400, deadline=None)
def test_weak_shock_satisfies_theta_beta_mach(mach: float, frac: float) -> None:
    theta = frac * gd.max_deflection(mach)
    beta = gd.weak_shock_angle(mach, theta)
    assert gd.deflection_from_wave_angle(mach, beta) == pytest.approx(theta, rel=1e-8, abs=1e-12)
    assert math.asin(1.0 / mach) < beta <= gd.max_wave_angle(mach) + 1e-9  # weak branch


def test_mach5_15deg_wedge_textbook() -> None:
    s = gd.oblique_shock(5.0, math.radians(15.0))
    assert math.degrees(s.beta) == pytest.approx(24.3, abs=0.05)
    assert s.pressure_ratio == pytest.approx(4.78, abs=0.01)
    assert s.mach == pytest.approx(3.50, abs=0.01)  # NACA 1135 chart


@given(mach=machs, frac=st.floats(0.01, 0.99))
@settings(max_examples=200, deadline=None)
def test_downstream_mach_matches_normal_component(mach: float, frac: float) -> None:
    theta = frac * gd.ATTACHED_FRACTION * gd.max_deflection(mach)
    s = gd.oblique_shock(mach, theta)
    mn1 = mach * math.sin(s.beta)
    mn2 = math.sqrt((1 + 0.2 * mn1**2) / (1.4 * mn1**2 - 0.2))  # normal-shock relation
    assert s.mach == pytest.approx(mn2 / math.sin(s.beta - theta), rel=1e-9)


def test_beyond_detachment_is_smooth_and_rising() -> None:
    mach = 4.0
    theta_s = gd.ATTACHED_FRACTION * gd.max_deflection(mach)
    with pytest.raises(ValueError, match="no attached shock"):
        gd.weak_shock_angle(mach, 1.01 * gd.max_deflection(mach))
    h = 1e-6
    p = [gd.oblique_shock(mach, theta_s + k * h).pressure_ratio for k in (-2, -1, 0, 1, 2)]
    left, right = (p[2] - p[0]) / (2 * h), (p[4] - p[2]) / (2 * h)
    assert right == pytest.approx(left, rel=1e-3)  # C^1 at the switch
    far = [gd.oblique_shock(mach, math.radians(d)).pressure_ratio for d in range(36, 90, 3)]
    assert all(b > a for a, b in itertools.pairwise(far))
    normal_shock = 1 + 2.8 / 2.4 * (mach**2 - 1)
    assert far[-1] < normal_shock


def test_mach_wave_limit() -> None:
    assert gd.weak_shock_angle(6.0, 0.0) == pytest.approx(math.asin(1 / 6))
    assert gd.weak_shock_angle(6.0, 1e-7) == pytest.approx(math.asin(1 / 6), abs=1e-6)


@given(mach=st.floats(1.0001, 60.0))
@settings(max_examples=300, deadline=None)
def test_prandtl_meyer_round_trip(mach: float) -> None:
    assert gd.inverse_prandtl_meyer(gd.prandtl_meyer(mach)) == pytest.approx(mach, rel=1e-9)


def test_prandtl_meyer_known_value() -> None:
    assert math.degrees(gd.prandtl_meyer(2.0)) == pytest.approx(26.3798, abs=1e-4)
    assert math.degrees(gd.NU_MAX) == pytest.approx(130.4541, abs=1e-4)


@given(mach=st.floats(1.001, 40.0))
@settings(max_examples=300, deadline=None)
def test_area_mach_round_trip(mach: float) -> None:
    assert gd.supersonic_mach_from_area_ratio(gd.area_ratio(mach)) == pytest.approx(mach, rel=1e-9)


def test_area_ratio_known_value() -> None:
    assert gd.area_ratio(2.0) == pytest.approx(1.6875)
    assert gd.area_ratio(1.0) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        gd.supersonic_mach_from_area_ratio(0.9)


@given(mach=st.floats(1.0, 30.0))
@settings(max_examples=200, deadline=None)
def test_rayleigh_inverse_round_trip(mach: float) -> None:
    r = gd.rayleigh_total_temperature_ratio(mach)
    assert gd.rayleigh_supersonic_mach(r) == pytest.approx(mach, rel=1e-7)


def test_rayleigh_known_values() -> None:
    # NACA 1135 Table: M = 2: Tt/Tt* = 0.7934, p/p* = 0.3636, T/T* = 0.5289
    assert gd.rayleigh_total_temperature_ratio(2.0) == pytest.approx(0.79339, abs=1e-5)
    assert gd.rayleigh_pressure_ratio(2.0) == pytest.approx(0.36364, abs=1e-5)
    assert gd.rayleigh_temperature_ratio(2.0) == pytest.approx(0.52893, abs=1e-5)
    assert gd.rayleigh_total_temperature_ratio(1.0) == pytest.approx(1.0)


def test_surface_flow_continuous_and_c1_at_zero() -> None:
    mach, h = 6.0, 1e-6
    up, down = gd.surface_flow(mach, h), gd.surface_flow(mach, -h)
    slope = (up.pressure_ratio - down.pressure_ratio) / (2 * h)
    assert slope == pytest.approx(1.4 * mach**2 / math.sqrt(mach**2 - 1), rel=1e-4)  # Ackeret
    assert gd.surface_flow(mach, 0.0).pressure_ratio == pytest.approx(1.0)


def test_soft_cap_is_c1_and_bounded() -> None:
    h = 1e-7
    assert gd.soft_cap(0.5, 0.85, 1.0) == 0.5
    assert (gd.soft_cap(0.85 + h, 0.85, 1.0) - gd.soft_cap(0.85, 0.85, 1.0)) / h == pytest.approx(
        1.0, rel=1e-5
    )
    assert gd.soft_cap(1.5, 0.85, 1.0) < 1.0
    assert gd.soft_cap(1e6, 0.85, 1.0) <= 1.0
